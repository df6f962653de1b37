"""Drive cycles for `biro simulate --cycle` (contract §4): target speed over time, maybe a route.

- `ece15`: the elementary urban cycle built from its definition (UNECE R83 Annex 4a / Directive
  70/220/EEC: idle, accelerate, steady, decelerate segments to 15, 32, 50 km/h; 195 s, 1013 m).
- `nedc`: 4 x ECE-15 (above) + the EUDC table; `eudc` alone.
- `wltc1` (WLTC class 1), `wmtc` (WMTC parts 1-3), `wmtc1` (its part 1, the class 1 cycle of
  slow L-category vehicles), `udds`: regulatory tables shipped as package data
  (`biro_core/data/cycles/*.csv`, converted by scripts/convert_cycles.py, which names the source
  and license in each file's header). A file of the same name in `$BIRO_CYCLES` overrides one.
- `paper-route`: the paper's test route (biro_core.route) with a target speed profile built
  from its speed limit, traffic lights, crossings, bump, U-turn and garage.
- a CSV path: `t_s,speed_mps[,elevation_m]` (aliases: `time_s`, `speed_kmh`, and FASTSim's
  `cycSecs,cycMps[,cycGrade]`, whose unit is in the name, so nothing is guessed).

Speeds are m/s, >= 0 along the direction of travel; elevation in metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError
from biro_core.route import (
    PAPER_EVENTS,
    PAPER_LENGTH_M,
    PAPER_START_LAT,
    PAPER_START_LON,
    PAPER_TURNS,
    PAPER_UTURN_M,
    Route,
    latlon_from_track,
    paper_route,
)

KMH = 1.0 / 3.6
MAX_GAP_S = 10.0  # a CSV cycle with a larger time step is refused (a hole, not a sample step)
MAX_SPEED_MPS = 100.0


@dataclass
class Cycle:
    """Target speed over time (1 Hz or finer) and, optionally, the road it is driven on.

    route None = flat road, constant heading. `notes` say what was reported while loading
    (skipped rows, clipped speeds, resampling) so the simulator can pass them on.
    """

    name: str
    t_s: np.ndarray
    speed_mps: np.ndarray
    route: Route | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def distance_m(self) -> float:
        """Distance of the target trace (trapezoid rule)."""
        return float(np.trapezoid(self.speed_mps, self.t_s))

    def speed_at(self, t: float | np.ndarray) -> np.ndarray:
        return np.interp(t, self.t_s, self.speed_mps)


def load_cycle(spec: str) -> Cycle:
    """A cycle name (see CYCLE_NAMES) or a path to a CSV; BiroInputError when unusable."""
    key = spec.strip().lower()
    if key in CYCLES:
        return CYCLES[key]()
    path = Path(spec)
    if not path.exists():
        raise BiroInputError(
            f"unknown cycle {spec!r}: expected {', '.join(CYCLE_NAMES)} or an existing CSV file"
        )
    return read_cycle_csv(path)


# ---------------------------------------------------------------------------------------------
# ECE-15 from its definition

# (operation, duration s, speed at the end km/h), UNECE R83 Annex 4a Appendix 1 Table 1 (and
# Directive 70/220/EEC Annex III): accelerations and decelerations are constant within an
# operation; "gear change" keeps the speed. Cumulative ends: 11 15 23 25 28 49 54 56 61 85 93
# 96 117 122 124 133 135 143 155 163 176 178 185 188 195.
ECE15_OPERATIONS: tuple[tuple[str, float, float], ...] = (
    ("idle", 11, 0.0),
    ("accelerate", 4, 15.0),  # 1.04 m/s²
    ("steady", 8, 15.0),
    ("decelerate", 2, 10.0),  # -0.69 m/s²
    ("decelerate, clutch disengaged", 3, 0.0),  # -0.92 m/s²
    ("idle", 21, 0.0),
    ("accelerate", 5, 15.0),  # 0.83 m/s²
    ("gear change", 2, 15.0),
    ("accelerate", 5, 32.0),  # 0.94 m/s²
    ("steady", 24, 32.0),
    ("decelerate", 8, 10.0),  # -0.75 m/s²
    ("decelerate, clutch disengaged", 3, 0.0),  # -0.92 m/s²
    ("idle", 21, 0.0),
    ("accelerate", 5, 15.0),  # 0.83 m/s²
    ("gear change", 2, 15.0),
    ("accelerate", 9, 35.0),  # 0.62 m/s²
    ("gear change", 2, 35.0),
    ("accelerate", 8, 50.0),  # 0.52 m/s²
    ("steady", 12, 50.0),
    ("decelerate", 8, 35.0),  # -0.52 m/s²
    ("steady", 13, 35.0),
    ("gear change", 2, 32.0),  # the table's next operation starts at 32 km/h
    ("decelerate", 7, 10.0),  # -0.86 m/s²
    ("decelerate, clutch disengaged", 3, 0.0),  # -0.92 m/s²
    ("idle", 7, 0.0),
)


def ece15(dt: float = 1.0) -> Cycle:
    """The ECE-15 elementary urban cycle, piecewise linear between its operations, sampled at dt.

    The definition leaves one step implicit: after the 35 km/h cruise, the gear change (2 s)
    ends at 32 km/h, where the -0.86 m/s² deceleration "32 -> 10 km/h" starts; it is taken
    as a linear 35 -> 32 km/h here.
    """
    knots_t = [0.0]
    knots_v = [0.0]
    for _op, dur, v_end in ECE15_OPERATIONS:
        knots_t.append(knots_t[-1] + dur)
        knots_v.append(v_end * KMH)
    t = np.arange(0.0, knots_t[-1] + 0.5 * dt, dt)
    v = np.interp(t, knots_t, knots_v)
    return Cycle("ece15", t, v, None, [])


# ---------------------------------------------------------------------------------------------
# regulatory tables shipped as package data


def cycles_dirs() -> list[Path]:
    """Folders searched before the package data: $BIRO_CYCLES when set."""
    env = os.environ.get("BIRO_CYCLES")
    return [Path(env)] if env else []


def table_cycle(name: str, first_s: float = 0.0, last_s: float | None = None) -> Cycle:
    """`<name>.csv` from $BIRO_CYCLES, else the shipped table, cut to [first_s, last_s]."""
    file = f"{name}.csv"
    override = next((d / file for d in cycles_dirs() if (d / file).is_file()), None)
    if override is not None:
        cyc = read_cycle_csv(override)
    else:
        res = resources.files("biro_core").joinpath("data", "cycles", file)
        with resources.as_file(res) as path:
            if not path.is_file():
                raise BiroInputError(f"drive cycle table {file} is missing from the installed package ({path})")
            cyc = read_cycle_csv(path)
    cyc.name = name
    if first_s or last_s is not None:
        keep = (cyc.t_s >= first_s - 1e-9) & (cyc.t_s <= (math.inf if last_s is None else last_s) + 1e-9)
        cyc = Cycle(name, cyc.t_s[keep] - first_s, cyc.speed_mps[keep], None, cyc.notes)
    return cyc


def wltc1() -> Cycle:
    """WLTC class 1 (1611 s, 11.43 km, max 64.4 km/h)."""
    return table_cycle("wltc1")


def eudc() -> Cycle:
    """The extra-urban driving cycle (400 s, max 120 km/h), the last part of the NEDC."""
    return table_cycle("eudc")


def nedc() -> Cycle:
    """NEDC: four ECE-15 (from their definition, the one source of ECE-15 here) and the EUDC."""
    urban = ece15()
    extra = eudc()
    period = urban.duration_s
    t = [urban.t_s] + [urban.t_s[1:] + k * period for k in range(1, 4)] + [extra.t_s[1:] + 4 * period]
    v = [urban.speed_mps] + [urban.speed_mps[1:]] * 3 + [extra.speed_mps[1:]]
    return Cycle("nedc", np.concatenate(t), np.concatenate(v), None, extra.notes)


def wmtc() -> Cycle:
    """WMTC parts 1-3 (1800 s, 28.9 km, max 125 km/h)."""
    return table_cycle("wmtc")


def wmtc1() -> Cycle:
    """WMTC part 1 (600 s, 4.07 km, max 60 km/h): the whole cycle of class 1 L-category vehicles."""
    cyc = table_cycle("wmtc", 0.0, 600.0)
    cyc.name = "wmtc1"
    return cyc


def udds() -> Cycle:
    """UDDS / FTP-72 (1369 s, 11.99 km, max 91.2 km/h)."""
    return table_cycle("udds")


# ---------------------------------------------------------------------------------------------
# user CSV

# header name -> (contract column, factor to SI). The unit is in the name: nothing is guessed.
CSV_ALIASES: dict[str, tuple[str, float]] = {
    "t_s": ("t_s", 1.0),
    "time_s": ("t_s", 1.0),
    "cycsecs": ("t_s", 1.0),
    "speed_mps": ("speed_mps", 1.0),
    "cycmps": ("speed_mps", 1.0),
    "speed_kmh": ("speed_mps", KMH),
    "elevation_m": ("elevation_m", 1.0),
    "cycgrade": ("grade", 1.0),
}


def read_cycle_csv(path: str | Path) -> Cycle:
    """A user cycle CSV. Policy, per case (every case is named with file, line and column):

    - missing t_s or speed column, fewer than 2 rows, time not strictly increasing, a time step
      > 10 s, a speed below -0.01 m/s or above 100 m/s: refused (BiroInputError) — each means
      the file is not what it claims, and no fix would be more than a guess;
    - a row whose t_s or speed is empty, unparsable or not finite: skipped and noted (the target
      is interpolated across it) unless the hole left is > 10 s, which is refused;
    - a speed in [-0.01, 0) (rounding noise): clipped to 0 and noted;
    - an empty or bad elevation/grade cell: interpolated from its neighbours and noted;
    - a time axis not starting at 0: shifted to 0 and noted; steps > 1 s: resampled to 1 Hz, noted.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise BiroInputError(f"cannot read cycle file {path}: {exc.strerror or exc}") from None
    lines = text.splitlines()
    notes: list[str] = []
    header_i = next((i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")), None)
    if header_i is None:
        raise BiroInputError(f"{path}: empty cycle file (no header)")
    raw_names = [c.strip() for c in lines[header_i].split(",")]
    mapping: dict[str, tuple[int, float]] = {}
    for j, raw in enumerate(raw_names):
        alias = CSV_ALIASES.get(raw.lower())
        if alias is None:
            continue
        target, factor = alias
        if target in mapping:
            raise BiroInputError(f"{path}, line {header_i + 1}: two columns give {target} ({raw!r})")
        mapping[target] = (j, factor)
    for need in ("t_s", "speed_mps"):
        if need not in mapping:
            raise BiroInputError(
                f"{path}, line {header_i + 1}: no {need} column (header: {', '.join(raw_names)}; "
                f"accepted: {', '.join(k for k, v in CSV_ALIASES.items() if v[0] == need)})"
            )
    cols = {name: [] for name in mapping}
    line_no: list[int] = []
    skipped: list[str] = []
    for i in range(header_i + 1, len(lines)):
        s = lines[i]
        if not s.strip() or s.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in s.split(",")]
        row: dict[str, float] = {}
        problem = None
        for name, (j, factor) in mapping.items():
            cell = cells[j] if j < len(cells) else ""
            try:
                value = float(cell) * factor if cell else math.nan
            except ValueError:
                value = math.nan
                if name in ("t_s", "speed_mps"):
                    problem = problem or f"line {i + 1}, column {raw_names[j]!r}: {cell!r} is not a number"
            if name in ("t_s", "speed_mps") and not math.isfinite(value):
                problem = problem or f"line {i + 1}, column {raw_names[j]!r}: {cell!r} is not a finite number"
            row[name] = value
        if problem:
            skipped.append(problem)
            continue
        for name, value in row.items():
            cols[name].append(value)
        line_no.append(i + 1)
    if skipped:
        notes.append(f"{path}: skipped {len(skipped)} row(s): " + "; ".join(skipped[:5]))
    if len(line_no) < 2:
        raise BiroInputError(f"{path}: a cycle needs at least 2 usable rows, found {len(line_no)}")
    t = np.asarray(cols["t_s"])
    v = np.asarray(cols["speed_mps"])
    tcol = raw_names[mapping["t_s"][0]]
    vcol = raw_names[mapping["speed_mps"][0]]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise BiroInputError(
            f"{path}, line {line_no[k]}, column {tcol!r}: time {t[k]:g} s does not increase "
            f"(previous {t[k - 1]:g} s on line {line_no[k - 1]})"
        )
    if np.any(dt > MAX_GAP_S):
        k = int(np.flatnonzero(dt > MAX_GAP_S)[0]) + 1
        raise BiroInputError(
            f"{path}, line {line_no[k]}, column {tcol!r}: gap of {dt[k - 1]:g} s after line "
            f"{line_no[k - 1]} (more than {MAX_GAP_S:g} s)"
        )
    if np.any(v < -0.01) or np.any(v > MAX_SPEED_MPS):
        k = int(np.flatnonzero((v < -0.01) | (v > MAX_SPEED_MPS))[0])
        raise BiroInputError(
            f"{path}, line {line_no[k]}, column {vcol!r}: speed {v[k]:g} m/s is impossible "
            f"(expected 0..{MAX_SPEED_MPS:g} m/s along the direction of travel)"
        )
    if np.any(v < 0):
        notes.append(f"{path}: clipped {int(np.sum(v < 0))} slightly negative speed(s) to 0")
        v = np.maximum(v, 0.0)
    if t[0] != 0.0:
        notes.append(f"{path}: time axis starts at {t[0]:g} s; shifted to 0")
        t = t - t[0]
    extra = {k: np.asarray(cols[k]) for k in ("elevation_m", "grade") if k in cols}
    if np.max(dt) > 1.0 + 1e-9:
        tn = np.arange(0.0, t[-1] + 1e-9, 1.0)
        if tn[-1] < t[-1]:
            tn = np.append(tn, t[-1])
        notes.append(f"{path}: time steps up to {np.max(dt):g} s; resampled to 1 Hz")
        extra = {k: _interp_nan(tn, t, a) for k, a in extra.items()}
        v = np.interp(tn, t, v)
        t = tn
    route = None
    if extra:
        name, values = next(iter(extra.items()))
        col = raw_names[mapping[name][0]]
        bad = ~np.isfinite(values)
        if np.all(bad):
            notes.append(f"{path}: column {col!r} is empty; flat road assumed")
        else:
            if np.any(bad):
                notes.append(f"{path}: {int(bad.sum())} empty or bad {col!r} cell(s) interpolated")
                values = _interp_nan(t, t, values)
            route = _route_from_profile(t, v, values, is_grade=(name == "grade"), name=path.name)
    return Cycle(path.stem, t, v, route, notes)


def _interp_nan(x_new: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.isfinite(y)
    if not np.any(ok):
        return np.full(x_new.shape, np.nan)
    return np.interp(x_new, x[ok], y[ok])


def _route_from_profile(t: np.ndarray, v: np.ndarray, values: np.ndarray, *, is_grade: bool, name: str) -> Route:
    """A straight road heading north from the paper route's start whose elevation follows the
    cycle's profile (the same place the simulator puts a flat cycle).

    The profile is given per time sample; it becomes a function of distance along the target
    trace. Samples at standstill add no distance and are merged (their mean is used).
    """
    d = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    if is_grade:  # FASTSim grade: rise over run; integrate it over distance
        grade = values
        z = np.concatenate(([0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]) * np.diff(d))))
    else:
        z = values
    du, inv = np.unique(np.round(d, 6), return_inverse=True)
    zu = np.bincount(inv, weights=z) / np.bincount(inv)
    if du.size < 2:
        du = np.array([0.0, 1.0])
        zu = np.array([zu[0], zu[0]])
    heading = np.zeros(du.size)
    lat, lon = latlon_from_track(du, heading, PAPER_START_LAT, PAPER_START_LON)
    return Route(du, zu, heading, lat, lon, name=name)


# ---------------------------------------------------------------------------------------------
# the paper route's target speed


@dataclass(frozen=True)
class PaperDriving:
    """How the paper route is driven (assumptions; see docs/telemetry.md, route section)."""

    cruise_mps: float = 29.0 * KMH  # just under the 30 km/h limit
    corner_mps: float = 18.0 * KMH  # 90° city corners
    crossing_mps: float = 20.0 * KMH  # slowing at a pedestrian crossing, nobody waiting
    bump_mps: float = 10.0 * KMH  # speed bump
    uturn_mps: float = 7.0 * KMH
    yard_mps: float = 9.0 * KMH  # garage exit/entry and the yard
    accel_mps2: float = 0.9  # gentle city acceleration ...
    accel_power_mps3: float = 3.5  # ... falling as 3.5/v above 3.9 m/s (a 4 kW car, ~450-530 kg)
    decel_mps2: float = 1.0
    # (outbound light index, direction 'out'/'back', red wait s): one red light at each light
    red_lights: tuple[tuple[int, str, float], ...] = ((0, "out", 20.0), (2, "out", 30.0), (1, "back", 25.0))
    stop_line_before_m: float = 8.0  # stop line before the intersection centre
    start_idle_s: float = 3.0
    end_idle_s: float = 3.0
    dt: float = 0.1  # 10 Hz target trace


PAPER_DRIVING = PaperDriving()


def paper_speed_limits(d: np.ndarray, drv: PaperDriving = PAPER_DRIVING) -> np.ndarray:
    """Speed cap [m/s] at round-trip distance d from every feature (both directions)."""
    L = PAPER_LENGTH_M
    cap = np.full_like(d, drv.cruise_mps)
    mirror = np.minimum(d, L - d)  # outbound distance of the same road point

    def near(x: float, half: float) -> np.ndarray:
        return np.abs(mirror - x) <= half

    cap[mirror <= PAPER_EVENTS.garage_yard_m] = drv.yard_mps
    for centre, _h in PAPER_TURNS:
        cap[near(centre, 8.0)] = np.minimum(cap[near(centre, 8.0)], drv.corner_mps)
    for c in PAPER_EVENTS.crossings_m:
        cap[near(c, 4.0)] = np.minimum(cap[near(c, 4.0)], drv.crossing_mps)
    b = near(PAPER_EVENTS.speed_bump_m, 3.0)
    cap[b] = np.minimum(cap[b], drv.bump_mps)
    u = np.abs(d - PAPER_UTURN_M) <= 8.0
    cap[u] = np.minimum(cap[u], drv.uturn_mps)
    return cap


def paper_stops(drv: PaperDriving = PAPER_DRIVING) -> list[tuple[float, float]]:
    """(round-trip distance of the stop, wait s) for the red lights, in driving order."""
    stops = []
    for idx, direction, wait in drv.red_lights:
        x = PAPER_EVENTS.traffic_lights_m[idx]
        d = x - drv.stop_line_before_m if direction == "out" else PAPER_LENGTH_M - x - drv.stop_line_before_m
        stops.append((d, wait))
    return sorted(stops)


def speed_profile_over_distance(
    d: np.ndarray, cap: np.ndarray, stops_idx: list[int], drv: PaperDriving = PAPER_DRIVING
) -> np.ndarray:
    """Fastest speed under `cap` with bounded acceleration/deceleration, 0 at the ends and stops.

    Forward pass: v² grows at most by 2·a(v)·Δd; backward pass: by 2·b·Δd, so every slow-down
    begins early enough for a comfortable deceleration.
    """
    v = cap.copy()
    v[0] = v[-1] = 0.0
    v[stops_idx] = 0.0
    dd = np.diff(d)
    for i in range(1, v.size):
        vp = v[i - 1]
        a = min(drv.accel_mps2, drv.accel_power_mps3 / max(vp, 1e-3))
        v[i] = min(v[i], math.sqrt(vp * vp + 2.0 * a * dd[i - 1]))
    for i in range(v.size - 2, -1, -1):
        vn = v[i + 1]
        v[i] = min(v[i], math.sqrt(vn * vn + 2.0 * drv.decel_mps2 * dd[i]))
    return v


def paper_route_cycle(drv: PaperDriving = PAPER_DRIVING, step_m: float = 0.1) -> Cycle:
    """Target speed over time on the recreated paper route (10 Hz, deterministic)."""
    n = int(round(PAPER_LENGTH_M / step_m)) + 1
    d = np.linspace(0.0, PAPER_LENGTH_M, n)
    cap = paper_speed_limits(d, drv)
    stops = paper_stops(drv)
    stop_idx = [int(round(s / step_m)) for s, _w in stops]
    v = speed_profile_over_distance(d, cap, stop_idx, drv)
    # time over distance: dt = Δd / mean speed (finite even into a stop, where one end is 0)
    vm = 0.5 * (v[1:] + v[:-1])
    seg_t = np.diff(d) / np.maximum(vm, 1e-9)
    t_knots = [0.0, drv.start_idle_s]
    v_knots = [0.0, 0.0]
    t = drv.start_idle_s
    waits = dict(zip(stop_idx, (w for _s, w in stops), strict=True))
    for i in range(1, n):
        t += seg_t[i - 1]
        t_knots.append(t)
        v_knots.append(v[i])
        if i in waits:
            t += waits[i]
            t_knots.append(t)
            v_knots.append(0.0)
    t_knots.append(t + drv.end_idle_s)
    v_knots.append(0.0)
    tk = np.asarray(t_knots)
    vk = np.asarray(v_knots)
    ts = np.arange(0.0, tk[-1] + 1e-9, drv.dt)
    vs = np.interp(ts, tk, vk)
    notes = [
        "paper-route: recreated from paper §2.2/§3.1 (2.44 km out and back, U-turn at 1220 m, "
        "3 traffic lights, 9 crossings, 1 speed bump, 19 m total climb); layout assumed, "
        "see docs/telemetry.md"
    ]
    return Cycle("paper-route", ts, vs, paper_route(), notes)



CYCLES: dict[str, Callable[[], Cycle]] = {
    "paper-route": paper_route_cycle,
    "ece15": ece15,
    "eudc": eudc,
    "nedc": nedc,
    "wltc1": wltc1,
    "wmtc": wmtc,
    "wmtc1": wmtc1,
    "udds": udds,
}
CYCLE_NAMES = tuple(CYCLES)


__all__ = [
    "Cycle",
    "ECE15_OPERATIONS",
    "PAPER_DRIVING",
    "PaperDriving",
    "Route",
    "CYCLES",
    "CYCLE_NAMES",
    "ece15",
    "eudc",
    "nedc",
    "latlon_from_track",
    "load_cycle",
    "paper_route_cycle",
    "read_cycle_csv",
    "table_cycle",
    "udds",
    "wltc1",
    "wmtc",
    "wmtc1",
]
