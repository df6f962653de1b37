"""The fleet report (OUT_DIR/report.html): one self-contained page for the operator.

What it shows, in the order a person asks: which cars to look at (ranked by distance from their own
history and from the fleet), what was found on each (effect, size, date, confidence), the trends of
every tracked parameter ride by ride (a rising R_i or C_r is seen at a glance), the rides that could
not be analysed, and — for a synthetic fleet with a truth file — whether the planted faults were
found. Figures are PNGs embedded as data URIs and the CSS is the diagnosis report's
(biro_core.report, biro_core.plots): no JavaScript, nothing outside the file.
"""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Any

from biro_core import plots
from biro_core.report import CSS, _e, _img
from biro_fleet.history import LABEL, CarHistory
from biro_fleet.ride_task import TRACKED

SCALE = {"r_i_ohm": (1000.0, "mΩ"), "aux_w": (1.0, "W"), "c_r": (1.0, ""), "loss_scale": (1.0, "×")}


def _num(x: Any, nd: int = 2) -> str:
    return f"{x:.{nd}f}" if isinstance(x, (int, float)) and math.isfinite(x) else "—"


def _time(text: str | None) -> datetime | None:
    try:
        return datetime.fromisoformat(str(text)) if text else None
    except ValueError:
        return None


def _fig_trends(cars: list[CarHistory]) -> bytes:
    """Each tracked parameter over time, every car a line: clean cars grey, flagged ones in colour."""
    fig, axes = plots.new_figure(11.0, 7.2, rows=2, cols=2)
    palette = ["#d9731a", "#8e44ad", "#b03030", "#2a9d4a", "#1f3b73", "#c71585", "#008b8b", "#8b4513"]
    flagged = [c for c in cars if c.flags]
    # over the date when every ride has one, else over the ride's number in the car's history
    dated = all(_time(r.get("start_utc")) is not None for c in cars for r in c.rows)

    def when(k: int, row: dict[str, Any]) -> Any:
        return _time(row.get("start_utc")) if dated else k + 1

    for ax, p in zip(axes, TRACKED):
        scale, unit = SCALE[p]
        for c in sorted(cars, key=lambda c: bool(c.flags)):
            pts = [(when(k, r), r.get(p)) for k, r in enumerate(c.rows) if not r.get("error")]
            pts = [(t, v * scale) for t, v in pts if t is not None and v is not None and math.isfinite(v)]
            if not pts:
                continue
            xs, ys = zip(*pts)
            if c.flags:
                col = palette[flagged.index(c) % len(palette)]
                ax.plot(xs, ys, "-o", ms=3, lw=1.4, color=col, label=c.vehicle_id)
                for f in c.flags:
                    t = when(f.ride_index, c.rows[f.ride_index])
                    if t is not None and f.parameter == p:
                        ax.axvline(t, color=col, lw=0.8, ls="--")
            else:
                ax.plot(xs, ys, "-", lw=0.6, color="#999999", alpha=0.6)
        ax.set_title(f"{LABEL[p]}{f' ({unit})' if unit and unit != '×' else ''} per ride")
        if not dated:
            ax.set_xlabel("ride (in the car's order)")
        ax.tick_params(axis="x", labelsize=7, rotation=20)
        ax.grid(alpha=0.3)
    if flagged:
        axes[0].legend(fontsize=7, loc="best")
    return plots.png_bytes(fig)


def _truth_section(scored: dict) -> list[str]:
    ok = not scored["missed"] and len(scored["false_flags"]) <= 1
    out = [
        "<h2 id='truth'>Planted faults (synthetic fleet)</h2>",
        f"<p id='truth-summary' class='verdict{'' if ok else ' none'}'>{len(scored['found'])} of "
        f"{scored['planted']} planted faults found on their car with the start within 2 rides; "
        f"{len(scored['false_flags'])} false flag(s) on the {scored['clean']} clean cars.</p>",
        "<table id='truth-table'><tr><th>car</th><th>planted</th><th>from ride</th><th>flagged from</th>"
        "<th>rides off</th><th>named</th></tr>",
    ]
    for f in scored["found"]:
        out.append(f"<tr class='sig'><td>{_e(f['vehicle_id'])}</td><td>{_e(f['fault'])}</td>"
                   f"<td>{_e(f['planted_from'])}</td><td>{_e(f['flagged_from'])}</td>"
                   f"<td class='num'>{f['rides_off']:+d}</td><td>{_e(f['effect'])}</td></tr>")
    for f in scored["missed"]:
        out.append(f"<tr><td>{_e(f['vehicle_id'])}</td><td>{_e(f['fault'])}</td><td>{_e(f['planted_from'])}</td>"
                   "<td>missed</td><td></td><td></td></tr>")
    out.append("</table>")
    for f in scored["false_flags"]:
        out.append(f"<p class='muted'>false flag on {_e(f['vehicle_id'])}: {_e('; '.join(f['flags']))}</p>")
    return out


def render(cars: list[CarHistory], joint: dict[str, dict[str, Any]], stats_line: str,
           scored: dict | None = None, failed: list[dict[str, Any]] | None = None) -> str:
    n_rides = sum(len(c.rows) for c in cars)
    flagged = [c for c in cars if c.flags]
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'><title>Fleet report</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1 id='headline'>Fleet report</h1>",
        f"<p id='summary'>{len(cars)} cars, {n_rides} rides; <b>{len(flagged)} car(s) flagged</b>. "
        f"<span class='muted'>{_e(stats_line)}</span></p>",
    ]
    if scored:
        parts += _truth_section(scored)
    parts += [
        "<h2 id='ranking'>Cars ranked</h2>",
        "<p class='muted'>Distance from own history: the largest step of any tracked parameter in standard "
        "errors (a flag needs the significance rules of <code>biro diagnose</code>, docs/fleet.md). Distance "
        "from the fleet: the largest robust z of the car's current parameters against the other cars'.</p>",
        "<table id='ranking-table'><tr><th>rank</th><th>car</th><th>flags</th><th>from own history (σ)</th>"
        "<th>from the fleet (z)</th><th>rides</th><th>failed</th></tr>",
    ]
    for k, c in enumerate(cars, 1):
        failed_n = sum(1 for r in c.rows if r.get("error"))
        parts.append(
            f"<tr{' class=sig' if c.flags else ''}><td class='num'>{k}</td><td>{_e(c.vehicle_id)}</td>"
            f"<td>{_e(', '.join(f.effect for f in c.flags) or '—')}</td>"
            f"<td class='num'>{_num(c.history_distance, 1)}</td><td class='num'>{_num(c.fleet_distance, 1)}</td>"
            f"<td class='num'>{len(c.rows)}</td><td class='num'>{failed_n}</td></tr>")
    parts.append("</table>")
    parts.append("<h2 id='effects'>Effects found per car</h2>")
    if not flagged:
        parts.append("<p>No car has a significant change: the fleet looks normal.</p>")
    parts.append("<table id='effects-table'><tr><th>car</th><th>effect</th><th>parameters</th><th>change</th>"
                 "<th>from</th><th>confidence</th><th>also moved</th></tr>")
    for c in flagged:
        for f in c.flags:
            scale, unit = SCALE[f.parameter]
            params = ", ".join(f"{k} = {v:.4g}" for k, v in f.effect_params.items()) or "—"
            parts.append(
                f"<tr class='sig'><td>{_e(c.vehicle_id)}</td><td><b>{_e(f.effect)}</b></td><td>{_e(params)}</td>"
                f"<td>{_e(LABEL[f.parameter])} {_num(f.before * scale, 4)} → {_num(f.after * scale, 4)} {_e(unit)} "
                f"({_e(f.change_text())})</td><td>{_e(f.from_ride_id)}<br><span class='muted'>"
                f"{_e((f.from_utc or '')[:16])}</span></td><td>{abs(f.z):.1f} σ, ΔBIC {f.delta_bic:+.0f}, held-out "
                f"{100 * f.heldout_gain:.0f} %</td><td>{_e('; '.join(f.also) or '—')}</td></tr>")
    parts.append("</table>")
    parts.append("<h2 id='joint'>Joint fit per car (current rides)</h2>"
                 "<table id='joint-table'><tr><th>car</th><th>rides</th><th>C_r</th><th>aux power (W)</th>"
                 "<th>copper loss c2 (W/(N·m)²)</th><th>R_i (mΩ, from voltage)</th><th>energy error after</th></tr>")
    for c in cars:
        j = joint.get(c.vehicle_id, {})
        r_i = c.current.get("r_i_ohm")
        parts.append(
            f"<tr><td>{_e(c.vehicle_id)}</td><td class='num'>{j.get('rides', 0)}</td>"
            f"<td class='num'>{_num(j.get('rolling.c_r'), 4)}</td>"
            f"<td class='num'>{_num(j.get('aux_load.power_w'), 0)}</td>"
            f"<td class='num'>{_num(j.get('motor_losses.c2_w_per_nm2'), 4)}</td>"
            f"<td class='num'>{_num(r_i * 1000 if r_i is not None else None, 2)}</td>"
            f"<td class='num'>{_num(j.get('energy_error_pct_median'), 1)} %</td></tr>")
    parts.append("</table>")
    parts.append("<h2 id='trends'>Trends ride by ride</h2>")
    if cars:
        parts.append(_img(_fig_trends(cars), "tracked parameters per ride, every car"))
    parts.append("<h2 id='failed'>Rides not analysed</h2>")
    if failed:
        parts.append("<table id='failed-table'><tr><th>car</th><th>ride</th><th>error</th></tr>")
        for r in failed:
            parts.append(f"<tr><td>{_e(r.get('vehicle_id'))}</td><td>{_e(r.get('ride_id'))}</td>"
                         f"<td>{_e(r.get('error'))}</td></tr>")
        parts.append("</table>")
    else:
        parts.append("<p>Every ride was analysed.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write(path: str | Path, html: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(html, encoding="utf-8")
    tmp.replace(path)
