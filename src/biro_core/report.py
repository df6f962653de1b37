"""The HTML diagnosis report (`biro diagnose RIDE --report OUT.html`): one self-contained file.

What a user looks at to see where the model is off and why: headline numbers, measured against
modeled battery power and energy, the residual over time, distance and each input, the energy by
effect, the ranked candidates with the top one's modeled power, and before/after for `--add`.

One file, nothing outside it: figures are PNGs embedded as base64 data URIs, CSS is inline and no
JavaScript is needed, so the report can be mailed, archived or opened offline. Long rides are
reduced for plotting (biro_core.plots), so a 1 h ride at 10 Hz is written in about a second and
weighs a few hundred kB. Signs: power positive drawn from the battery, residual = measured −
modeled (positive: the car used more than the model says).
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from biro_core import plots
from biro_core.atmosphere import ZERO_C_K
from biro_core.effects import effect_class
from biro_core.errors import BiroInputError
from biro_core.numerics import cumulative_trapezoid
from biro_core.residuals import terminal_power
from biro_core.seams import MARGIN_S, Seam, ride_seams

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:24px auto;max-width:1100px;
color:#1b1b1b;line-height:1.4;padding:0 12px}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;margin-top:1.6em;border-bottom:2px solid #1f3b73}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #ccd;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#eef1f8}td.num{text-align:right;font-variant-numeric:tabular-nums}
.headline td.num{font-size:1.15em;font-weight:600}
.verdict{font-size:1.1em;padding:8px 12px;background:#f4f7ee;border-left:5px solid #2a9d4a;margin:.8em 0}
.verdict.none{background:#f3f3f3;border-left-color:#888}
tr.sig td{background:#f1faf2}tr.nj td{color:#777}
img{max-width:100%;height:auto;display:block;margin:.5em 0}
.muted{color:#666;font-size:.9em}ul.notes li{margin:.2em 0}
"""


def write_report(diagnosis: Any, path: str | Path) -> None:
    """Write the diagnosis as one self-contained HTML file at `path` (BiroInputError if it cannot)."""
    out = Path(path)
    if not out.resolve().parent.is_dir():
        raise BiroInputError(f"--report {out}: the folder {out.resolve().parent} does not exist")
    text = render_report(diagnosis)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BiroInputError(f"--report {out}: cannot write ({exc.strerror or exc})") from None


def render_report(d: Any) -> str:
    """The report as an HTML string (see the module docstring for what it shows)."""
    ride = d.ride
    t = np.asarray(ride.inputs.t_s, dtype=float)
    tr = t - t[0]
    meas = np.asarray(ride.measured_power, dtype=float)
    model_p = np.asarray(d.modeled_power, dtype=float)
    resid = meas - model_p
    src = getattr(ride.telemetry, "source", "") or "ride"
    seams = _seams(d)
    parts: list[str] = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>biro diagnosis: {_e(Path(str(src)).name)}</title><style>{CSS}</style></head><body>",
        f"<h1 id='headline'>Diagnosis of {_e(Path(str(src)).name)}</h1>",
        f"<p class='muted'>{_e(str(src))} · profile {_e(d.model.profile.name)} · {int(t.size)} samples</p>",
        _headline(d),
        _verdict(d),
        "<h2 id='power'>Battery power and energy</h2>",
        "<p>Measured (V·I at the pack terminals) against modeled battery power, and the energy both "
        "add up to over the ride.</p>",
        _seams_note(seams),
        _img(
            _fig_power(tr, meas, model_p, None, zoom=worst_window(d), seams=seams),
            "measured and modeled battery power and cumulative energy",
        ),
        "<h2 id='residual'>Where the model is off</h2>",
        "<p>Residual = measured − modeled battery power (positive: the car drew more than the model "
        "says). Over time and distance, then against each input with the mean per bin.</p>",
        _img(_fig_residual_time(tr, ride.distance, resid, seams), "residual over time and distance"),
    ]
    img, skipped = _fig_residual_inputs(d, resid)
    if img:
        parts.append(_img(img, "residual against speed, acceleration, slope, SOC, temperature, heading"))
    if skipped:
        parts.append("<p class='muted'>Not plotted: " + "; ".join(_e(s) for s in skipped) + ".</p>")
    parts.append(_worst_table(d.failures, bool(seams)))
    parts += _energy_by_effect(d)
    parts += _candidates(d, tr, meas, model_p)
    if d.added:
        parts += _before_after(d, tr, meas)
    parts += _notes(d)
    parts.append("<p class='muted'>Written by <code>biro diagnose --report</code>.</p></body></html>")
    return "\n".join(parts)


# --- sections ----------------------------------------------------------------------------------


def _headline(d: Any) -> str:
    ride = d.ride
    e_meas = ride.measured_energy_j / 3600.0
    e_mod = float(np.sum(ride.weights * d.modeled_power)) / 3600.0
    dist = float(ride.distance[-1] - ride.distance[0])
    rows = [
        ("measured battery energy", f"{e_meas:.1f} Wh"),
        ("modeled battery energy", f"{e_mod:.1f} Wh"),
        ("energy error (modeled − measured)", _pct(d.energy_error_pct)),
        ("power RMSE", f"{d.rmse_power_w:.1f} W"),
        ("duration", _duration(ride.duration_s)),
        ("distance", f"{dist / 1000:.2f} km"),
        ("consumption, measured", f"{e_meas / (dist / 1e5) / 1000:.2f} kWh/100 km" if dist > 1 else "n/a"),
        ("crew mass", f"{ride.inputs.crew_mass_kg:.0f} kg"),
    ]
    body = "".join(f"<tr><th>{_e(k)}</th><td class='num'>{_e(v)}</td></tr>" for k, v in rows)
    effects = ", ".join(_e(n) for n in d.model.names)
    body += f"<tr><th>model effects</th><td>{effects}</td></tr>"
    if d.added:
        body += "<tr><th>added (--add)</th><td>" + ", ".join(_e(a.effect) for a in d.added) + "</td></tr>"
    return f"<table class='headline' id='headline-table'>{body}</table>"


def _verdict(d: Any) -> str:
    sig = [c for c in d.candidates if c.significant]
    if not sig:
        return "<p class='verdict none' id='verdict'>No missing effect is supported by this ride.</p>"
    c = sig[0]
    return (
        f"<p class='verdict' id='verdict'>Missing effect: <b>{_e(c.effect)}</b> {_e(_params(c.effect, c.params))}"
        f" — power RMSE {d.rmse_power_w:.1f} → {c.rmse_power_w_after:.1f} W, energy error "
        f"{_pct(d.energy_error_pct)} → {_pct(c.energy_error_pct_after)}. "
        f"Try <code>--add {_e(c.effect)}</code>.</p>"
    )


def _seams(d: Any) -> list[Seam]:
    """The ride's splices and gaps (biro_core.seams), in seconds from the start of the record."""
    t = np.asarray(d.ride.inputs.t_s, dtype=float)
    if t.size == 0:
        return []
    t0 = float(t[0])
    tel = d.ride.telemetry
    found = ride_seams(t, getattr(tel, "meta", {}) or {}, getattr(tel, "columns", None))
    return [Seam(s.kind, s.t_start_s - t0, s.t_end_s - t0) for s in found]


def _seams_note(seams: list[Seam]) -> str:
    """What the marks on the time plots are: where the record is not one continuous recording."""
    if not seams:
        return ""
    splices = [s for s in seams if s.kind == "splice"]
    gaps = [s for s in seams if s.kind == "gap"]
    fills = [s for s in seams if s.kind == "fill"]
    said = []
    if splices:
        said.append(
            f"{len(splices)} splice(s), where the importer found recordings joined (a speed step no car makes), "
            "at " + ", ".join(f"{s.t_start_s:.1f} s" for s in splices[:20]) + " (red dashed lines)"
        )
    if gaps:
        said.append(
            f"{len(gaps)} gap(s) in the time axis, "
            + ", ".join(f"{s.t_start_s:.1f}–{s.t_end_s:.1f} s" for s in gaps[:20])
            + " (grey bands)"
        )
    if fills:
        said.append(
            f"{len(fills)} stretch(es) where speed, voltage and current lie on straight lines, filled in by "
            "interpolation rather than measured, "
            + ", ".join(f"{s.t_start_s:.1f}–{s.t_end_s:.1f} s" for s in fills[:20])
            + " (purple bands)"
        )
    return (
        "<p class='muted' id='seams'>This record is not one continuous recording: " + _e("; ".join(said)) + ". "
        "Across them the acceleration, slope and energy are derived over a jump, so the residual there says "
        f"nothing about the model: the worst stretches leave out every window within {MARGIN_S:g} s of one.</p>"
    )


def _mark_seams(ax: Any, seams: list[Seam], scale: float = 1.0, label: bool = False) -> None:
    """Splices as red dashed lines, gaps as grey bands, fills as purple bands; time axis in s / `scale`."""
    said: set[str] = set()
    for s in seams:
        text = s.kind if label and s.kind not in said else None
        said.add(s.kind)
        if s.kind == "splice":
            ax.axvline(s.t_start_s / scale, color="#d62728", lw=1.0, ls="--", label=text, zorder=4)
        else:
            color = "#999999" if s.kind == "gap" else "#9467bd"
            ax.axvspan(s.t_start_s / scale, s.t_end_s / scale, color=color, alpha=0.3, lw=0, label=text)


def _worst_table(failures: dict, seams: bool = False) -> str:
    worst = (failures or {}).get("worst_stretches") or []
    if not worst:
        return ""
    rows = "".join(
        f"<tr><td class='num'>{w['t_start_s']:.0f}–{w['t_end_s']:.0f} s</td>"
        f"<td class='num'>{w['mean_residual_w']:+.1f} W</td></tr>"
        for w in worst
    )
    return (
        "<h3>Worst 30 s stretches</h3><table id='worst'><tr><th>time from the start of the record</th>"
        f"<th>mean residual</th></tr>{rows}</table>"
        + (f"<p class='muted'>Windows within {MARGIN_S:g} s of a splice, gap or fill are not ranked.</p>" * seams)
    )


def _energy_by_effect(d: Any) -> list[str]:
    ev = d.model.evaluate(d.ride.inputs)
    by = ev.energy_by_effect()
    names = list(by)
    wh = np.array([by[n] / 3600.0 for n in names])
    fig, (ax,) = plots.new_figure(11.0, 3.4)
    fig.subplots_adjust(left=0.14)  # room for the effect names
    colors = ["#59a14f" if v < 0 else "#4e79a7" for v in wh]
    ax.barh(names[::-1], wh[::-1], color=colors[::-1])
    for i, v in enumerate(wh[::-1]):
        ax.text(v, i, f" {v:.1f} Wh ", va="center", ha="left" if v >= 0 else "right", fontsize=9)
    ax.axvline(0, color="#444", lw=0.8)
    ax.set_xlabel("energy over the ride, Wh (forces: ∫F·v dt; negative = returned or dissipated)")
    pad = 0.25 * max(float(np.max(np.abs(wh))), 1e-6)
    ax.set_xlim(min(0.0, float(wh.min())) - pad, max(0.0, float(wh.max())) + pad)
    ax.grid(axis="x", alpha=0.3)
    rows = "".join(f"<tr><td>{_e(n)}</td><td class='num'>{by[n] / 3600:.2f} Wh</td></tr>" for n in names)
    return [
        "<h2 id='energy-by-effect'>Energy by effect</h2>",
        "<p>The model's own accounting on this ride's inputs (<code>Model.evaluate(...).energy_by_effect()"
        "</code>): each force as ∫F·v dt (a descent or a slow-down returns energy), the drive loss, friction "
        f"braking (dissipated), auxiliaries and the battery's I²R; they add up to the energy drawn from the "
        f"cells. Battery "
        f"energy at the terminals by this evaluation: {ev.battery_energy_j / 3600:.1f} Wh.</p>",
        _img(plots.png_bytes(fig), "energy by effect"),
        f"<table id='energy-table'><tr><th>part</th><th>energy</th></tr>{rows}</table>",
        _closed_sum(d),
    ]


def _closed_sum(d: Any) -> str:
    """The same energy as a sum that closes on the battery energy (biro_core.breakdown)."""
    from biro_core.breakdown import energy_breakdown

    bd = energy_breakdown(d.model, d.ride)
    parts, term = bd["parts"], bd["terminal_energy_j"]

    def share(x: float) -> str:
        return f"{100 * x / term:+.1f} %" if abs(term) > 1e-9 else "n/a"

    rows = "".join(
        f"<tr><td>{_e(n)}</td><td class='num'>{v / 3600:.2f} Wh</td><td class='num'>{share(v)}</td></tr>"
        for n, v in parts.items()
        if n != "battery_loss"
    )
    rows += (
        f"<tr><th>= battery, terminals (V·I)</th><th class='num'>{term / 3600:.2f} Wh</th><th></th></tr>"
        f"<tr><td>battery_loss (I²R)</td><td class='num'>{parts['battery_loss'] / 3600:.2f} Wh</td><td></td></tr>"
        f"<tr><th>= cells (V_oc·I, the SOC drop)</th><th class='num'>{bd['cell_energy_j'] / 3600:.2f} Wh</th>"
        "<th></th></tr>"
    )
    mods = "".join(
        f"<li>{_e(n)}: {v / 3600:+.2f} Wh (battery energy with it minus without, same ride)</li>"
        for n, v in bd["modifiers"].items()
    )
    return (
        "<h3>As a sum that closes on the battery energy</h3><p>Forces as ∫F·v dt (signed), plus the braking "
        "heat of the friction brakes (the motors did not recover it), plus the drive loss as charged, plus "
        "auxiliaries, equals the modeled battery energy exactly (<code>biro_core.breakdown</code>).</p>"
        f"<table id='closed-sum'><tr><th>part</th><th>energy</th><th>share of V·I</th></tr>{rows}</table>"
        + (f"<ul>{mods}</ul>" if mods else "")
    )


def _candidates(d: Any, tr: np.ndarray, meas: np.ndarray, model_p: np.ndarray) -> list[str]:
    out = ["<h2 id='candidates-section'>Candidate effects, best first</h2>"]
    if not d.candidates:
        out.append("<p>The catalog has no effect left that is not in the model.</p>")
        return out
    head = (
        "<tr><th>#</th><th>effect</th><th>significant</th><th>fitted parameters</th><th>RMSE after</th>"
        "<th>energy error after</th><th>ΔBIC</th><th>held-out gain</th><th>reason</th></tr>"
    )
    rows = []
    for i, c in enumerate(d.candidates, 1):
        cls = "sig" if c.significant else ("" if c.judged else "nj")
        sig = "yes" if c.significant else ("no" if c.judged else "not judged")
        rows.append(
            f"<tr class='{cls}'><td class='num'>{i}</td><td><b>{_e(c.effect)}</b></td><td>{sig}</td>"
            f"<td>{_e(_params(c.effect, c.params)) or '—'}</td>"
            f"<td class='num'>{_num(c.rmse_power_w_after, ' W')}</td>"
            f"<td class='num'>{_pct(c.energy_error_pct_after)}</td>"
            f"<td class='num'>{_num(c.delta_bic, '', 0)}</td>"
            f"<td class='num'>{_num(100 * c.cv_gain if _fin(c.cv_gain) else math.nan, ' %', 1)}</td>"
            f"<td>{_e(c.reason)}</td></tr>"
        )
    out.append(f"<table id='candidates'>{head}{''.join(rows)}</table>")
    top = d.candidates[0]
    if top.judged and top.params is not None:
        with_top = terminal_power(d.model.with_effect(top.effect, top.params), d.ride.inputs)
        label = f"with {top.effect} {_params(top.effect, top.params)}"
        verdict = "significant" if top.significant else "not significant: shown for comparison only"
        out.append(
            f"<h3>The top candidate: {_e(top.effect)} ({verdict})</h3>"
            f"<p>Modeled power with <b>{_e(top.effect)}</b> added "
            f"at its fitted values ({_e(_params(top.effect, top.params))}): power RMSE "
            f"{d.rmse_power_w:.1f} → {top.rmse_power_w_after:.1f} W, energy error {_pct(d.energy_error_pct)} → "
            f"{_pct(top.energy_error_pct_after)}.</p>"
        )
        out.append(
            _img(
                _fig_power(tr, meas, model_p, (with_top, label), zoom=worst_window(d), seams=_seams(d)),
                f"modeled power with {top.effect}",
            )
        )
    return out


def _before_after(d: Any, tr: np.ndarray, meas: np.ndarray) -> list[str]:
    rows = "".join(
        f"<tr><td><b>{_e(a.effect)}</b></td><td>{_e(_params(a.effect, a.params))}</td>"
        f"<td>{'fitted on this ride' if a.fitted else 'as given'}</td>"
        f"<td class='num'>{a.rmse_before:.1f} → {a.rmse_after:.1f} W</td>"
        f"<td class='num'>{_pct(a.energy_error_pct_before)} → {_pct(a.energy_error_pct_after)}</td></tr>"
        for a in d.added
    )
    names = ", ".join(a.effect for a in d.added)
    return [
        "<h2 id='before-after'>Before and after --add</h2>",
        "<table id='added'><tr><th>effect</th><th>parameters</th><th>values</th><th>power RMSE</th>"
        f"<th>energy error</th></tr>{rows}</table>",
        _img(
            _fig_power(
                tr,
                meas,
                np.asarray(d.base_power),
                (np.asarray(d.modeled_power), f"after --add {names}"),
                base_label="before (model without the added effects)",
                zoom=worst_window(d),
                seams=_seams(d),
            ),
            "power and cumulative energy before and after",
        ),
    ]


def _notes(d: Any) -> list[str]:
    out = ["<h2 id='notes'>Notes</h2>"]
    notes = list(d.notes)
    if not notes:
        out.append("<p>The ride has every input the diagnosis uses.</p>")
    else:
        out.append("<ul class='notes'>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>")
    issues = list(getattr(d.ride.telemetry, "issues", []) or [])
    if issues:
        shown = issues[:50]
        out.append(
            f"<p>{len(issues)} rows were reported and skipped while reading"
            + (" (the first 50):" if len(issues) > 50 else ":")
            + "</p>"
        )
        out.append("<ul class='notes'>" + "".join(f"<li><code>{_e(str(i))}</code></li>" for i in shown) + "</ul>")
    else:
        out.append("<p>No rows were skipped while reading.</p>")
    return out


# --- figures -----------------------------------------------------------------------------------


def _fig_power(
    tr: np.ndarray,
    meas: np.ndarray,
    modeled: np.ndarray,
    extra: tuple[np.ndarray, str] | None,
    base_label: str = "modeled",
    zoom: tuple[float, float] | None = None,
    seams: list[Seam] | None = None,
) -> bytes:
    """Power over time (bin means), a full-resolution zoom on `zoom` (s from the start; the worst
    stretch), and cumulative energy (measured, modeled, optionally a third series)."""
    rows = 3 if zoom is not None else 2
    fig, axes = plots.new_figure(11.0, 2.8 * rows, rows, 1)
    ax1, ax2 = axes[0], axes[-1]
    x_min = tr / 60.0
    series = [(meas, "measured", plots.COLORS["measured"]), (modeled, base_label, plots.COLORS["modeled"])]
    if extra is not None:
        series.append((extra[0], extra[1], plots.COLORS["after"]))
    sel = None
    if zoom is not None:
        sel = np.flatnonzero((tr >= zoom[0]) & (tr <= zoom[1]))
        sel = sel[plots.stride(sel.size, plots.MAX_POINTS)] if sel.size else sel
    for i, (y, label, color) in enumerate(series):
        z = 3 if i == 0 else 2  # the measurement on top, thin and dark, so a close model does not hide it
        lw = 0.8 if i == 0 else 1.3
        xs, ys = plots.bin_mean_trace(x_min, y)
        ax1.plot(xs, ys / 1000.0, lw=lw, label=label, color=color, zorder=z)
        if sel is not None and sel.size:
            axes[1].plot(tr[sel], y[sel] / 1000.0, lw=lw + 0.3, label=label, color=color, zorder=z)
        e = cumulative_trapezoid(np.nan_to_num(y), tr) / 3600.0
        xs, es = plots.bin_mean_trace(x_min, e)
        ax2.plot(xs, es, lw=lw + 0.6, label=f"{label}: {e[-1]:.1f} Wh", color=color, zorder=z)
    k = int(np.ceil(tr.size / plots.MAX_POINTS))
    dt = float(np.median(np.diff(tr))) if tr.size > 1 else 0.0
    ax1.set_ylabel("battery power, kW")
    ax1.set_xlabel("time, min")
    ax1.set_title(f"battery power (means of {k} samples, {k * dt:.1f} s)" if k > 1 else "battery power")
    ax1.legend(fontsize=8, loc="upper right", framealpha=0.85)
    if zoom is not None:
        ax1.axvspan(zoom[0] / 60.0, zoom[1] / 60.0, color="#f5c242", alpha=0.3, lw=0)
        axes[1].set_title(f"zoom on the worst stretch (shaded above): {zoom[0]:.0f}–{zoom[1]:.0f} s, every sample")
        axes[1].set_ylabel("battery power, kW")
        axes[1].set_xlabel("time, s")
    if seams:
        _mark_seams(ax1, seams, 60.0, label=True)
        _mark_seams(ax2, seams, 60.0)
        if zoom is not None:
            _mark_seams(axes[1], [s for s in seams if s.t_end_s >= zoom[0] and s.t_start_s <= zoom[1]])
        ax1.legend(fontsize=8, loc="upper right", framealpha=0.85)
    ax2.set_ylabel("energy, Wh")
    ax2.set_xlabel("time, min")
    ax2.legend(fontsize=8, loc="upper left", framealpha=0.85)
    for ax in axes:
        ax.grid(alpha=0.3)
    return plots.png_bytes(fig)


def worst_window(d: Any, width_s: float = 120.0) -> tuple[float, float] | None:
    """A window of `width_s` (s from the start of the record) centred on the worst 30 s stretch."""
    worst = (d.failures or {}).get("worst_stretches") or []
    t = d.ride.inputs.t_s
    if not worst or t.size < 2:
        return None
    span = float(t[-1] - t[0])
    mid = 0.5 * (worst[0]["t_start_s"] + worst[0]["t_end_s"]) - float(t[0])
    a = min(max(0.0, mid - 0.5 * width_s), max(0.0, span - width_s))
    return a, min(span, a + width_s)


def _power_scale(values: np.ndarray) -> tuple[float, str]:
    """W for a residual of a small car, kW once it runs into kilowatts (keeps tick labels short)."""
    big = float(np.nanpercentile(np.abs(values), 99.5)) if np.isfinite(values).any() else 0.0
    return (1000.0, "kW") if big >= 2000.0 else (1.0, "W")


def _fig_residual_time(
    tr: np.ndarray, distance: np.ndarray, resid: np.ndarray, seams: list[Seam] | None = None
) -> bytes:
    fig, (ax1, ax2) = plots.new_figure(11.0, 3.2, 1, 2)
    scale, unit = _power_scale(resid)
    for ax, x, xlabel in ((ax1, tr / 60.0, "time, min"), (ax2, (distance - distance[0]) / 1000.0, "distance, km")):
        order = np.argsort(x, kind="stable")
        xs, ys = plots.bin_mean_trace(x[order], resid[order])
        ax.plot(xs, ys / scale, lw=0.8, color=plots.COLORS["residual"])
        ax.axhline(0, color="#444", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"residual, {unit}")
        ax.grid(alpha=0.3)
    if seams:
        _mark_seams(ax1, seams, 60.0, label=True)
        d_km = (distance - distance[0]) / 1000.0
        _mark_seams(ax2, [Seam(s.kind, *np.interp([s.t_start_s, s.t_end_s], tr, d_km)) for s in seams])
        ax1.legend(fontsize=8, loc="upper right", framealpha=0.85)
    ax1.set_title("residual over time")
    ax2.set_title("residual over distance")
    return plots.png_bytes(fig)


def residual_inputs(d: Any) -> tuple[list[tuple[str, str, np.ndarray]], list[str]]:
    """The inputs the residual is plotted against: (key, axis label, values) and what was skipped, why."""
    ride, inp = d.ride, d.ride.inputs
    found: list[tuple[str, str, np.ndarray]] = [
        ("speed", "speed, km/h", np.asarray(inp.speed) * 3.6),
        ("accel", "acceleration, m/s²", np.asarray(inp.accel)),
    ]
    skipped: list[str] = []
    if "slope" in ride.available:
        found.append(("slope", "slope, % (positive uphill)", 100.0 * np.asarray(inp.slope)))
    else:
        skipped.append("slope (the ride has no usable elevation or pressure profile, or is flat)")
    optional = [
        (
            "soc",
            "SOC, %",
            None if inp.soc_measured is None else 100.0 * np.asarray(inp.soc_measured),
            "no soc_pct column",
        ),
        (
            "ambient_temp",
            "ambient temperature, °C",
            None if inp.ambient_temp_k is None else np.asarray(inp.ambient_temp_k) - ZERO_C_K,
            "no ambient_temp_c column",
        ),
        (
            "heading",
            "heading, deg (0 = north, clockwise)",
            None if inp.heading is None else np.degrees(np.asarray(inp.heading)) % 360.0,
            "no heading_deg column or GNSS track",
        ),
    ]
    for key, label, x, why in optional:
        if x is None or not np.isfinite(x).any():
            skipped.append(f"{label.split(',')[0]} ({why})")
            continue
        span = float(np.nanmax(x) - np.nanmin(x))
        if span < 1e-6:
            skipped.append(f"{label.split(',')[0]} (constant at {float(np.nanmean(x)):.1f} throughout)")
            continue
        found.append((key, label, x))
    return found, skipped


def _fig_residual_inputs(d: Any, resid: np.ndarray) -> tuple[bytes | None, list[str]]:
    found, skipped = residual_inputs(d)
    if not found:
        return None, skipped
    cols = 3
    rows = int(math.ceil(len(found) / cols))
    fig, axes = plots.new_figure(11.0, 2.9 * rows, rows, cols)
    w = d.ride.weights
    idx = plots.stride(resid.size)
    scale, unit = _power_scale(resid)
    lim = np.nanpercentile(np.abs(resid), 99.5) * 1.2 / scale if resid.size else 1.0
    for ax, (_key, label, x) in zip(axes, found):
        # bins and x-limits over the central 99 % of the samples: one GNSS or slope outlier must not
        # squeeze the whole cloud into one bin (the outliers stay in the scatter, just off-axis)
        lo, hi = np.nanpercentile(x, [0.5, 99.5])
        if hi <= lo:
            lo, hi = float(np.nanmin(x)), float(np.nanmax(x))
        ax.scatter(x[idx], resid[idx] / scale, s=3, alpha=0.25, color=plots.COLORS["residual"], linewidths=0)
        inside = (x >= lo) & (x <= hi)
        c, m, _share = plots.binned_means(x[inside], resid[inside], w[inside])
        ax.plot(c, m / scale, "o-", color=plots.COLORS["bins"], ms=4, lw=1.5, label="bin mean")
        ax.axhline(0, color="#444", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel(f"residual, {unit}")
        if hi > lo:
            pad = 0.03 * (hi - lo)
            ax.set_xlim(lo - pad, hi + pad)
        if lim > 0:
            ax.set_ylim(-lim, lim)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    for ax in axes[len(found) :]:
        ax.set_visible(False)
    return plots.png_bytes(fig), skipped


# --- formatting --------------------------------------------------------------------------------


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f"<img alt='{_e(alt)}' src='data:image/png;base64,{data}'>"


def _params(effect: str, params: dict[str, float] | None) -> str:
    """'power_w = 150 W, …' with each parameter's unit from the catalog."""
    if not params:
        return ""
    cls = effect_class(effect)
    out = []
    for k, v in params.items():
        try:
            unit = cls.param(k).unit
        except Exception:  # a parameter the catalog no longer has: show it without a unit
            unit = ""
        unit = "" if unit in ("-", "") else f" {unit}"
        out.append(f"{k} = {v:.4g}{unit}")
    return ", ".join(out)


def _e(s: Any) -> str:
    return html.escape(str(s), quote=True)


def _fin(x: Any) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _pct(x: Any) -> str:
    return f"{x:+.1f} %" if _fin(x) else "n/a"


def _num(x: Any, unit: str, nd: int = 1) -> str:
    return f"{x:.{nd}f}{unit}" if _fin(x) else "—"


def _duration(s: float) -> str:
    s = float(s)
    h, rem = divmod(int(round(s)), 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min {sec:02d} s" if h else f"{m} min {sec:02d} s"
