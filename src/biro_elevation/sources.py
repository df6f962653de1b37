"""The single elevation sources before fusion: barometer, GNSS (altitude and track), outside profiles.

Each function turns raw columns into altitude measurements with a per-sample noise level (m, 1σ;
inf = unusable) and reports what it refused, with the time where it happened. Nothing here
guesses a value to cover a hole: a refused sample is simply absent for the filter.
The checks that need memory (`BaroGate`, `TrackGate`) work one sample at a time, so the live node
and the offline fusion run the very same code (through `step.FusionStep`); `check_pressure` and
`gate_track` run them over whole columns.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biro_core.atmosphere import ZERO_C_K, altitude_difference
from biro_core.errors import BiroInputError
from biro_core.geo import to_local_m

PRESSURE_RANGE_PA = (30_000.0, 110_000.0)  # BME280 operating range is 300..1100 hPa
TEMP_RANGE_C = (-40.0, 85.0)  # BME280 operating range


@dataclass
class SourceReport:
    """What a source refused and why: one message per event, plus counts for diagnostics."""

    messages: list[str] = field(default_factory=list)
    rejected: int = 0

    def add(self, msg: str, n: int = 1) -> None:
        self.messages.append(msg)
        self.rejected += n


# ------------------------------------------------------------------------------------ barometer
class BaroGate:
    """The barometer's sample checks, in time order, and its altitude: `push(t, p, temp_k)` per sample.

    Refuses NaN, values outside the sensor's range, repeats (a value equal to the previous one is
    either held by a bus log or a frozen sensor: no news either way) and spikes (a step faster than
    `max_rate_pa_s` plus 5 Pa, i.e. ~12 m/s of climb: no road does that). Identical readings for
    longer than `frozen_s` (longer for a coarsely quantized logger) mark the sensor *frozen*: a live
    BME280 always shows its 0.2 Pa noise. A step that persists (>= 3 s, consistent) is the new truth:
    the gate re-anchors on it. Accepted samples return the barometric altitude (m) relative to the
    first one, summed layer by layer with each layer's mean temperature (`altitude_difference`).
    """

    def __init__(self, frozen_s: float = 3.0, max_rate_pa_s: float = 150.0, report: SourceReport | None = None):
        self.frozen_s = frozen_s
        self.max_rate_pa_s = max_rate_pa_s
        self.report = report if report is not None else SourceReport()
        self.refused = 0  # every sample not used: out of range, frozen, spike
        self.frozen_samples = 0
        self.frozen = False
        self.run_p: float | None = None  # the current run of identical values: value, first/last time, count
        self.run_t0 = self.run_t1 = 0.0
        self.run_n = 0
        self.resolution = math.inf  # smallest step seen between different values: the logger's resolution
        self.p_last: float | None = None  # last accepted sample: pressure, time, temperature (K)
        self.t_last = -math.inf
        self.temp_last_k = 0.0
        self.altitude_m = 0.0
        self.spikes: list[tuple[float, float]] = []  # refused steps not yet resolved: (t, p)
        self.out_of_range = 0
        self.first_out_of_range: tuple[float, float] | None = None

    def push(self, t: float, p: float, temp_k: float) -> float | None:
        """Barometric altitude (m) of this sample, or None if refused."""
        if not math.isfinite(p):
            return None
        if not PRESSURE_RANGE_PA[0] <= p <= PRESSURE_RANGE_PA[1]:
            self.refused += 1
            self.out_of_range += 1
            if self.first_out_of_range is None:
                self.first_out_of_range = (t, p)
            return None
        if p == self.run_p:
            self._repeat(t)
            return None
        self._end_run()
        if self.run_p is not None:
            self.resolution = min(self.resolution, abs(p - self.run_p))
        self.run_p, self.run_t0, self.run_t1, self.run_n = p, t, t, 1
        return self._spike_gate(t, p, temp_k)

    def _repeat(self, t: float) -> None:
        self.run_n += 1
        self.run_t1 = t
        # a 1 Pa logger may truly not change for a while: the frozen time scales with the resolution
        res = self.resolution if math.isfinite(self.resolution) else 0.0
        if t - self.run_t0 > self.frozen_s * max(1.0, res / 0.2):
            self.frozen = True
        if self.frozen:
            self.frozen_samples += 1
            self.refused += 1

    def _end_run(self) -> None:
        if self.frozen:
            self.report.add(
                f"pressure_pa frozen at {self.run_p:.2f} Pa from t={self.run_t0:.1f} s to t={self.run_t1:.1f} s "
                f"({self.run_n} samples): barometer ignored there",
                0,
            )
        self.frozen = False

    def _spike_gate(self, t: float, p: float, temp_k: float) -> float | None:
        if self.p_last is not None:
            dt = max(t - self.t_last, 1e-3)
            if abs(p - self.p_last) > self.max_rate_pa_s * dt + 5.0:
                self.spikes.append((t, p))
                if not (len(self.spikes) >= 2 and t - self.spikes[0][0] >= 3.0 and self._consistent()):
                    self.refused += 1
                    return None
                # the new level persists: it is the truth, re-anchor on it
                self.report.add(
                    f"pressure_pa stepped by {self.spikes[0][1] - self.p_last:+.0f} Pa at t={self.spikes[0][0]:.1f} s "
                    "and stayed: barometer re-anchored",
                    0,
                )
                self.refused -= len(self.spikes) - 1
                self.spikes = []
            elif self.spikes:
                self._report_spikes()
            self.altitude_m += altitude_difference(self.p_last, p, 0.5 * (self.temp_last_k + temp_k))
        self.p_last, self.t_last, self.temp_last_k = p, t, temp_k
        return self.altitude_m

    def _consistent(self) -> bool:
        v = [q for _, q in self.spikes]
        span = self.spikes[-1][0] - self.spikes[0][0]
        return max(v) - min(v) < 150.0 * max(span, 1.0) * 0.2 + 10.0

    def _report_spikes(self) -> None:
        t0, p0 = self.spikes[0]
        self.report.add(f"pressure_pa: {len(self.spikes)} spike sample(s) from t={t0:.1f} s ({p0:.1f} Pa) refused", 0)
        self.spikes = []

    def finish(self) -> SourceReport:
        """Report what is still open at the end of the ride (a frozen run, unresolved spikes, range refusals)."""
        self._end_run()
        if self.spikes:
            self._report_spikes()
        if self.out_of_range:
            t0, p0 = self.first_out_of_range
            self.report.add(
                f"pressure_pa: {self.out_of_range} values outside {PRESSURE_RANGE_PA[0]:.0f}.."
                f"{PRESSURE_RANGE_PA[1]:.0f} Pa refused (first {p0:.1f} Pa at t={t0:.1f} s)",
                0,
            )
            self.out_of_range = 0
        self.report.rejected = self.refused
        return self.report


def baro_altitude(
    pressure_pa: np.ndarray,
    temp_c: np.ndarray | None,
    t_s: np.ndarray,
    frozen_s: float = 3.0,
    max_rate_pa_s: float = 150.0,
    report: SourceReport | None = None,
) -> np.ndarray:
    """`BaroGate` over a whole column: barometric altitude (m) relative to the first used sample, NaN
    where refused.

    Hypsometric formula layer by layer, dh = (R_d·T̄/g)·ln(p_prev/p) with T̄ the mean of the two
    layers' air temperatures (K), so a warm day stretches the height scale as the real atmosphere
    does (~0.37 %/K). Only differences matter: the absolute offset and the slow weather drift are
    the fusion's `baro_offset` state. `temp_c` (°C, NaN where absent) is held from its last valid
    reading, as a live node has it (15 °C before any).
    """
    gate = BaroGate(frozen_s, max_rate_pa_s, report)
    p = np.asarray(pressure_pa, float)
    temp = hold_temperature(temp_c, len(p)) + ZERO_C_K
    z = np.full(len(p), np.nan)
    for i, (ti, pi, ki) in enumerate(zip(np.asarray(t_s, float).tolist(), p.tolist(), temp.tolist(), strict=True)):
        a = gate.push(ti, pi, ki)
        if a is not None:
            z[i] = a
    gate.finish()
    return z


def check_pressure(
    p: np.ndarray,
    t_s: np.ndarray,
    frozen_s: float = 3.0,
    max_rate_pa_s: float = 150.0,
    report: SourceReport | None = None,
) -> np.ndarray:
    """Mask of the pressure samples `BaroGate` uses (range, repeats, frozen, spikes)."""
    return np.isfinite(baro_altitude(p, None, t_s, frozen_s, max_rate_pa_s, report))


def hold_last(
    values: np.ndarray | None, n: int, good: np.ndarray | None = None, default: float = math.nan
) -> np.ndarray:
    """Each row's last `good` value so far (finite ones when `good` is None), `default` before any:
    what a live node holds from its latest message (temperature, pDOP)."""
    if values is None:
        return np.full(n, default)
    v = np.asarray(values, float)
    ok = np.isfinite(v) if good is None else good
    last = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
    return np.where(last >= 0, v[np.maximum(last, 0)], default)


def hold_temperature(temp_c: np.ndarray | None, n: int, default: float = 15.0) -> np.ndarray:
    """Each sample's air temperature (°C): the last reading within the sensor's range, else `default`."""
    if temp_c is None:
        return np.full(n, default)
    t = np.asarray(temp_c, float)
    return hold_last(t, n, np.isfinite(t) & (t >= TEMP_RANGE_C[0]) & (t <= TEMP_RANGE_C[1]), default)


# ------------------------------------------------------------------------------------ GNSS
def gnss_sigma(
    pdop: np.ndarray | None, n: int, base_m: float = 2.5, max_pdop: float = 7.0, missing_pdop: float = 5.0
) -> np.ndarray:
    """1σ of GNSS altitude (m): base·pDOP; inf (rejected) above `max_pdop`.

    pDOP ≤ 4 good, 5–7 acceptable, > 7 poor (paper §3.1.2). Vertical error of a single-frequency
    receiver is ~1.5–2× the horizontal one, hence base 2.5 m per unit of DOP. A missing pDOP
    counts as `missing_pdop` (acceptable, not good).
    """
    if pdop is None:
        d = np.full(n, missing_pdop)
    else:
        d = np.asarray(pdop, float).copy()
        d[~np.isfinite(d) | (d <= 0)] = missing_pdop
    s = base_m * np.maximum(d, 1.0)
    s[d > max_pdop] = np.inf
    return s


class TrackGate:
    """GNSS fixes consistent with the distance the wheels travelled, one fix at a time: `push(t, lat, lon, d)`.

    A fix more than `slack`·(wheel distance since the last accepted fix) + `margin_m` away from it
    is a jump (multipath, a cold start in the garage) and refused: sampling the DEM there would
    draw a cliff. If `confirm` consecutive refused fixes agree with each other, the old anchor
    was the wrong one and the track re-anchors on the last of them. `confirm` = 10 (10 s at 1 Hz):
    a multipath excursion holds a constant offset for several seconds, and with 5 the gate took
    an 8 s, 300 m excursion for the track (DEM-only slope RMSE 0.0177 against 0.0139 with 10).
    Invalid coordinates (out of range, NaN, "null island" 0/0 of a receiver without a fix) are refused.
    """

    def __init__(
        self, margin_m: float = 25.0, slack: float = 1.3, confirm: int = 10, report: SourceReport | None = None
    ):
        self.margin_m, self.slack, self.confirm = margin_m, slack, confirm
        self.report = report if report is not None else SourceReport()
        self.anchor: tuple[float, float, float] | None = None  # lat, lon, wheel distance of the last accepted fix
        self.pending: list[tuple[float, float, float, float]] = []  # refused since: lat, lon, distance, t
        self.refused = 0
        self.invalid = 0
        self.jumps = 0  # excursions off the track
        self.first_jump_t = math.nan

    def push(self, t: float, lat: float, lon: float, dist_m: float) -> bool:
        """True if the fix is on the track (or re-anchors it)."""
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180) or (
            lat == 0.0 and lon == 0.0
        ):
            self.invalid += 1
            return False
        if self.anchor is None or self._near(self.anchor, lat, lon, dist_m):
            self.anchor = (lat, lon, dist_m)
            self.pending = []
            return True
        if not self.pending:
            self.jumps += 1
            if self.jumps == 1:
                self.first_jump_t = t
        self.pending.append((lat, lon, dist_m, t))
        self.refused += 1
        if len(self.pending) >= self.confirm:
            p0 = self.pending[0]
            if all(self._near(p0, q[0], q[1], q[2]) for q in self.pending[1:]):
                e, n = to_local_m(lat, lon, self.anchor[0], self.anchor[1])
                self.report.add(
                    f"GNSS track re-anchored at t={p0[3]:.1f} s ({math.hypot(e, n):.0f} m from the old anchor)", 0
                )
                self.refused -= 1
                self.anchor = (lat, lon, dist_m)
                self.pending = []
                return True
        return False

    def _near(self, ref: tuple[float, ...], lat: float, lon: float, dist_m: float) -> bool:
        e, n = to_local_m(lat, lon, ref[0], ref[1])
        return math.hypot(e, n) <= self.slack * (dist_m - ref[2]) + self.margin_m

    def finish(self) -> SourceReport:
        n_bad = self.refused + self.invalid
        if n_bad:
            self.report.add(
                f"GNSS: {n_bad} fixes refused ({self.jumps} jump(s) off the wheel-odometry track, first at "
                f"t={self.first_jump_t:.1f} s, or invalid coordinates)",
                n_bad,
            )
        return self.report


def gate_track(
    t_s: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    dist_m: np.ndarray,
    margin_m: float = 25.0,
    report: SourceReport | None = None,
) -> np.ndarray:
    """`TrackGate` over whole columns: mask of the fixes on the track (NaN rows are no fix: False)."""
    gate = TrackGate(margin_m, report=report)
    lat = np.asarray(lat, float)
    lon = np.asarray(lon, float)
    ok = np.zeros(len(lat), bool)
    for i in np.flatnonzero(np.isfinite(lat) | np.isfinite(lon)):
        ok[i] = gate.push(float(t_s[i]), float(lat[i]), float(lon[i]), float(dist_m[i]))
    gate.finish()
    return ok


# ------------------------------------------------------------------------------------ outside profile
def read_gpx(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat, lon, ele) of every track/route point with an <ele> in a GPX file (route planners)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise BiroInputError(f"{path}: unreadable GPX ({exc})") from exc
    pts = []
    for el in root.iter():
        tag = re.sub(r"^\{.*\}", "", el.tag)
        if tag not in ("trkpt", "rtept", "wpt"):
            continue
        ele = next((c for c in el if re.sub(r"^\{.*\}", "", c.tag) == "ele"), None)
        try:
            la, lo = float(el.attrib["lat"]), float(el.attrib["lon"])
            e = float(ele.text) if ele is not None and ele.text else math.nan
        except (KeyError, ValueError) as exc:
            raise BiroInputError(f"{path}: point without valid lat/lon/ele ({exc})") from exc
        pts.append((la, lo, e))
    if not pts:
        raise BiroInputError(f"{path}: no track or route points")
    a = np.array(pts, float)
    return a[:, 0], a[:, 1], a[:, 2]


class ProfileTracker:
    """An outside profile's elevation at each GNSS fix, following the ride along the profile fix by fix.

    The first fix searches the whole profile; later ones only within `window_m` of the last
    matched position plus the distance travelled since, so an out-and-back profile does not jump
    to the other leg and a scale error of the wheel distance does not accumulate.
    """

    def __init__(
        self, lat: np.ndarray, lon: np.ndarray, ele: np.ndarray, window_m: float = 150.0, max_offset_m: float = 30.0
    ):
        ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(ele)
        if ok.sum() < 2:
            raise BiroInputError("outside profile: fewer than two points with lat, lon and ele")
        self.lat0, self.lon0 = float(lat[ok][0]), float(lon[ok][0])
        self.px, self.py = to_local_m(lat[ok], lon[ok], self.lat0, self.lon0)
        self.ele = np.asarray(ele[ok], float)
        self.pd = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(self.px), np.diff(self.py)))])
        self.window_m = window_m
        self.max_offset_m = max_offset_m
        self.pos: float | None = None  # last matched position along the profile (m)
        self.dist_at_pos = 0.0

    def match(self, lat: float, lon: float, dist_m: float) -> float:
        """Profile elevation (m) at the fix, NaN if no segment within max_offset_m."""
        tx, ty = to_local_m(np.array([lat]), np.array([lon]), self.lat0, self.lon0)
        if self.pos is None:
            cand = np.arange(len(self.pd) - 1)
        else:
            expect = self.pos + max(dist_m - self.dist_at_pos, 0.0)
            cand = np.flatnonzero((self.pd[:-1] <= expect + self.window_m) & (self.pd[1:] >= expect - self.window_m))
            if cand.size == 0:
                return math.nan
        ax, ay = self.px[cand], self.py[cand]
        vx, vy = self.px[cand + 1] - ax, self.py[cand + 1] - ay
        L2 = np.maximum(vx * vx + vy * vy, 1e-9)
        u = np.clip(((tx[0] - ax) * vx + (ty[0] - ay) * vy) / L2, 0.0, 1.0)
        d2 = (ax + u * vx - tx[0]) ** 2 + (ay + u * vy - ty[0]) ** 2
        k = int(np.argmin(d2))
        if d2[k] > self.max_offset_m**2:
            return math.nan
        c = int(cand[k])
        self.pos = float(self.pd[c] + u[k] * (self.pd[c + 1] - self.pd[c]))
        self.dist_at_pos = dist_m
        return float(self.ele[c] + u[k] * (self.ele[c + 1] - self.ele[c]))
