"""Per-car history: each tracked parameter ride by ride, a change flagged with its date and size.

Input: the rows of `ride_task.analyse_ride` (no raw data). For each car, in time order, each tracked
parameter (`ride_task.TRACKED`: C_r, aux power, drive-loss scale, R_i) is a series of per-ride
estimates. A change is a step: one level before ride j, another from ride j on. The best j is the one
that leaves the least squared scatter. It is flagged only under the rules `biro diagnose` uses for an
effect (biro_core.diagnose; its thresholds are imported, not copied), with rides as the samples:
(1) ΔBIC = n·ln(SSE_step/SSE_flat) + 2·ln n < −10 (two extra parameters: the size and the date);
(2) held out: the rides are cut alternately into A and B; the step fitted on A (at the same date)
    must predict B better than a flat level fitted on A, and the reverse, and lower the held-out
    squared error by ≥ 2 % in total;
(3) it must matter: the step changes the ride's energy by ≥ 3 % (for R_i, the voltage sag I·R_i by
    ≥ 3 %) and is more than 3 standard errors of the step.
At least 3 rides before and 3 after are needed: a car's first or last two rides cannot raise a flag.

What a flag names: the effect of its parameter (aux_w → aux_load, c_r → rolling, r_i_ohm →
battery_resistance, loss_scale → motor_losses), unless the per-ride diagnoses after the change
mostly name `extra_mass` as significant (a load shows in C_r and in the torque-squared losses, and
the diagnosis tells it apart by its inertia): then it is a load, with the diagnoses' median mass.

Ranking: distance from own history = the largest |z| of any parameter's best step (flagged or not);
distance from the fleet = the largest robust z (median, 1.4826·MAD) of the car's current level of a
parameter against the other cars' current levels.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from biro_core.diagnose import CV_GAIN_MIN, DELTA_BIC_MAX, ENERGY_GAIN_MIN
from biro_fleet.ride_task import TRACKED

MIN_SIDE = 3  # rides before and after a change
SIGMA_MIN = 3.0  # the step in standard errors (rule 3, as the energy arm of biro diagnose)
EFFECT_OF = {"aux_w": "aux_load", "c_r": "rolling", "r_i_ohm": "battery_resistance", "loss_scale": "motor_losses"}
LABEL = {"aux_w": "aux power", "c_r": "C_r", "r_i_ohm": "R_i", "loss_scale": "drive-loss scale"}
UNIT = {"aux_w": "W", "c_r": "", "r_i_ohm": "Ω", "loss_scale": "×"}
LOAD_SHARE = 0.5  # share of the rides after a change whose diagnosis names extra_mass: a load


@dataclass
class Step:
    """The best single step of one parameter's series and how it fares under the significance rules."""

    parameter: str
    index: int  # first ride (in time order, among the car's usable rides) at the new level
    before: float
    after: float
    se: float  # standard error of after − before
    delta_bic: float
    heldout_gain: float
    folds_ok: bool
    energy_share: float  # |change| as a share of the ride's energy (R_i: of the sag)
    significant: bool = False
    reason: str = ""

    @property
    def change(self) -> float:
        return self.after - self.before

    @property
    def z(self) -> float:
        return self.change / self.se if self.se > 0 else math.inf


def best_step(x: np.ndarray, min_side: int = MIN_SIDE) -> tuple[int, float, float] | None:
    """(j, SSE of the step at j, SSE flat) of the least-squares single step; None when too short."""
    n = x.size
    if n < 2 * min_side:
        return None
    sse0 = float(np.sum((x - x.mean()) ** 2))
    best = None
    for j in range(min_side, n - min_side + 1):
        a, b = x[:j], x[j:]
        sse = float(np.sum((a - a.mean()) ** 2) + np.sum((b - b.mean()) ** 2))
        if best is None or sse < best[1]:
            best = (j, sse)
    return best[0], best[1], sse0


def _heldout(x: np.ndarray, j: int) -> tuple[float, bool]:
    """Alternate rides A/B: the step (at j) fitted on one half against a flat level fitted on it, on the other."""
    idx = np.arange(x.size)
    folds, sse_step, sse_flat = [], 0.0, 0.0
    for part in (0, 1):
        train, test = idx % 2 == part, idx % 2 != part
        tb, ta = train & (idx < j), train & (idx >= j)
        if not tb.any() or not ta.any():
            return 0.0, False
        pred = np.where(idx < j, x[tb].mean(), x[ta].mean())
        s1 = float(np.sum((x[test] - pred[test]) ** 2))
        s0 = float(np.sum((x[test] - x[train].mean()) ** 2))
        folds.append(s1 < s0)
        sse_step += s1
        sse_flat += s0
    gain = 1.0 - sse_step / sse_flat if sse_flat > 0 else 0.0
    return gain, all(folds)


def judge_step(parameter: str, x: np.ndarray, energy_per_unit: np.ndarray, energy_j: np.ndarray) -> Step | None:
    """The best step of series `x` judged by the three rules (module docstring); None when too short."""
    found = best_step(x)
    if found is None:
        return None
    j, sse1, sse0 = found
    n = x.size
    before, after = float(x[:j].mean()), float(x[j:].mean())
    s = math.sqrt(sse1 / max(n - 2, 1))
    se = s * math.sqrt(1.0 / j + 1.0 / (n - j))
    dbic = n * math.log(max(sse1, 1e-300) / max(sse0, 1e-300)) + 2.0 * math.log(n)
    gain, folds_ok = _heldout(x, j)
    change = after - before
    if parameter == "r_i_ohm":
        share = abs(change) / abs(before) if before else math.inf
    else:
        mean_energy = max(float(np.nanmean(np.abs(energy_j))), 1e-9)
        share = abs(change) * float(np.nanmean(np.abs(energy_per_unit))) / mean_energy
    step = Step(parameter, j, before, after, se, dbic, gain, folds_ok, share)
    why = []
    if not dbic < DELTA_BIC_MAX:
        why.append(f"ΔBIC {dbic:+.0f} (needs < {DELTA_BIC_MAX:.0f})")
    if not (folds_ok and gain >= CV_GAIN_MIN):
        why.append(f"held-out gain {100 * gain:.0f} % (needs ≥ {100 * CV_GAIN_MIN:.0f} % in both halves)")
    if share < ENERGY_GAIN_MIN:
        why.append(f"changes the {'sag' if parameter == 'r_i_ohm' else 'energy'} by {100 * share:.1f} % "
                   f"(needs ≥ {100 * ENERGY_GAIN_MIN:.0f} %)")
    if abs(step.z) < SIGMA_MIN:
        why.append(f"{abs(step.z):.1f} standard errors (needs ≥ {SIGMA_MIN:.0f})")
    step.significant = not why
    step.reason = (f"ΔBIC {dbic:+.0f}, held-out gain {100 * gain:.0f} %, {abs(step.z):.1f} σ" if step.significant
                   else "; ".join(why))
    return step


@dataclass
class Flag:
    """A significant change on a car: what, from which ride and date, how large, how sure."""

    vehicle_id: str
    parameter: str
    effect: str
    from_ride_id: str
    from_utc: str | None
    ride_index: int  # among the car's rides in time order (failed rides included), 0-based
    before: float
    after: float
    change: float
    change_pct: float
    z: float
    delta_bic: float
    heldout_gain: float
    effect_params: dict[str, float] = field(default_factory=dict)
    also: list[str] = field(default_factory=list)  # other parameters the same change moved

    def describe(self) -> str:
        what = (f"{self.effect} ({', '.join(f'{k} = {v:.4g}' for k, v in self.effect_params.items())})"
                if self.effect_params else self.effect)
        return (f"{what}: {LABEL[self.parameter]} {self.before:.4g} → {self.after:.4g} {UNIT[self.parameter]} "
                f"({self.change_text()}) from {self.from_ride_id} ({(self.from_utc or '?')[:10]}), "
                f"{abs(self.z):.1f} σ").replace("  ", " ")

    def change_text(self) -> str:
        """'+18 %' of the level before; for the aux power (≈ 0 W on a healthy car) '+387 W'."""
        if self.parameter == "aux_w" or not math.isfinite(self.change_pct):
            return f"{self.change:+.0f} {UNIT[self.parameter]}"
        return f"{self.change_pct:+.0f} %"


def _sort_key(row: dict[str, Any]) -> tuple:
    return (row.get("start_utc") or "", str(row.get("ride_id") or ""), str(row.get("path") or ""))


def _load_evidence(rows_after: list[dict[str, Any]]) -> dict[str, float] | None:
    """The diagnoses' median extra mass when most rides after a change name extra_mass as significant."""
    masses = []
    for r in rows_after:
        if r.get("significant") and r.get("top_effect") == "extra_mass" and r.get("top_effect_params"):
            masses.append(json.loads(r["top_effect_params"]).get("mass_kg", math.nan))
    if rows_after and len(masses) >= LOAD_SHARE * len(rows_after):
        return {"mass_kg": float(np.nanmedian(masses))}
    return None


def merge_flags(flags: list[Flag], within: int = 2) -> list[Flag]:
    """One fault moves several parameters at once (a load: the loss scale, C_r, and the aux power the fit trades
    against them): changes within `within` rides of a surer one are its echo, and are kept as `also` of it."""
    kept: list[Flag] = []
    for f in sorted(flags, key=lambda f: -abs(f.z)):
        host = next((k for k in kept if abs(k.ride_index - f.ride_index) <= within), None)
        if host is None:
            kept.append(f)
        else:
            host.also.append(f"{LABEL[f.parameter]} {f.change_text()}")
    return sorted(kept, key=lambda f: f.ride_index)


@dataclass
class CarHistory:
    vehicle_id: str
    rows: list[dict[str, Any]]  # every ride of the car, time order (failed ones included)
    steps: dict[str, Step]
    flags: list[Flag]
    current: dict[str, float]  # each parameter's level in the current regime (after the last flag)
    regime_start: int  # index in `rows` where the current regime starts
    history_distance: float = 0.0
    fleet_distance: float = 0.0
    fleet_z: dict[str, float] = field(default_factory=dict)
    trend: dict[str, tuple[float, float]] = field(default_factory=dict)  # per 30 days (slope, its standard error)


def trend_per_30_days(days: np.ndarray, x: np.ndarray) -> tuple[float, float] | None:
    """Least-squares slope of x over time, per 30 days, and its standard error (a slow rise, e.g. an ageing
    pack's R_i, that no single step explains); None with fewer than 4 rides or all on one day."""
    if x.size < 4 or np.ptp(days) <= 0:
        return None
    a = np.column_stack([np.ones_like(days), days - days.mean()])
    coef, *_ = np.linalg.lstsq(a, x, rcond=None)
    resid = x - a @ coef
    s2 = float(np.sum(resid**2)) / (x.size - 2)
    se = math.sqrt(s2 / float(np.sum((days - days.mean()) ** 2)))
    return 30.0 * float(coef[1]), 30.0 * se


def car_history(vehicle_id: str, rows: list[dict[str, Any]]) -> CarHistory:
    """Steps and flags of one car from its rows (any order; sorted here by start time)."""
    rows = sorted(rows, key=_sort_key)
    good = [i for i, r in enumerate(rows) if not r.get("error")]
    steps: dict[str, Step] = {}
    flags: list[Flag] = []
    for p in TRACKED:
        idx = [i for i in good if rows[i].get(p) is not None and math.isfinite(rows[i][p])]
        if len(idx) < 2 * MIN_SIDE:
            continue
        x = np.array([rows[i][p] for i in idx])
        per_unit = np.array([rows[i].get(f"e_per_{p}") or math.nan for i in idx], dtype=float)
        energy = np.array([(rows[i].get("energy_wh") or math.nan) * 3600.0 for i in idx], dtype=float)
        step = judge_step(p, x, per_unit, energy)
        if step is None:
            continue
        steps[p] = step
        if step.significant:
            at = idx[step.index]
            effect, params = EFFECT_OF[p], {}
            if p in ("c_r", "loss_scale"):
                load = _load_evidence([rows[i] for i in idx[step.index:]])
                if load:
                    effect, params = "extra_mass", load
            if effect == "aux_load":
                params = {"power_w": step.change}
            flags.append(Flag(
                vehicle_id, p, effect, str(rows[at].get("ride_id")), rows[at].get("start_utc"), at,
                step.before, step.after, step.change, 100.0 * step.change / step.before if step.before else math.inf,
                step.z, step.delta_bic, step.heldout_gain, params,
            ))
    flags = merge_flags(flags)
    regime = max((f.ride_index for f in flags), default=0)
    current = {}
    for p in TRACKED:
        vals = [rows[i][p] for i in good if i >= regime and rows[i].get(p) is not None and math.isfinite(rows[i][p])]
        if vals:
            current[p] = float(np.median(vals))
    hist = max((abs(s.z) for s in steps.values() if math.isfinite(s.z)), default=0.0)
    trend = {}
    for p in TRACKED:
        pts = [(_days(rows[i].get("start_utc")), rows[i].get(p)) for i in good]
        pts = [(d, v) for d, v in pts if d is not None and v is not None and math.isfinite(v)]
        found = trend_per_30_days(np.array([d for d, _ in pts]), np.array([v for _, v in pts])) if pts else None
        if found:
            trend[p] = found
    return CarHistory(vehicle_id, rows, steps, flags, current, regime, history_distance=hist, trend=trend)


def _days(text: str | None) -> float | None:
    from datetime import datetime

    try:
        return datetime.fromisoformat(str(text)).timestamp() / 86_400.0 if text else None
    except ValueError:
        return None


def fleet_histories(rows: list[dict[str, Any]]) -> list[CarHistory]:
    """Every car's history, with its distance from the fleet, ranked: farthest from own history or fleet first."""
    by_car: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_car.setdefault(str(r.get("vehicle_id") or "unknown"), []).append(r)
    cars = [car_history(v, rs) for v, rs in sorted(by_car.items())]
    for p in TRACKED:
        levels = np.array([c.current.get(p, math.nan) for c in cars], dtype=float)
        ok = np.isfinite(levels)
        if ok.sum() < 3:
            continue
        med = float(np.median(levels[ok]))
        mad = 1.4826 * float(np.median(np.abs(levels[ok] - med)))
        spread = mad if mad > 0 else float(np.std(levels[ok])) or 1.0
        for c, lv in zip(cars, levels):
            if math.isfinite(lv):
                c.fleet_z[p] = (lv - med) / spread
    for c in cars:
        c.fleet_distance = max((abs(z) for z in c.fleet_z.values()), default=0.0)
    cars.sort(key=lambda c: (-len(c.flags), -max(c.history_distance, c.fleet_distance), c.vehicle_id))
    return cars


def flag_json(f: Flag) -> dict[str, Any]:
    d = asdict(f)
    return {k: (round(v, 6) if isinstance(v, float) and math.isfinite(v) else v) for k, v in d.items()}
