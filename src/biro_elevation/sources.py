"""The single elevation sources before fusion: barometer, GNSS (altitude and track), outside profiles.

Each function turns raw columns into altitude measurements with a per-sample noise level (m, 1σ;
inf = unusable) and reports what it refused, with the time where it happened. Nothing here
guesses a value to cover a hole: a refused sample is simply absent for the filter.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biro_core.atmosphere import G0  # m/s², standard gravity (the one barometric altimetry is defined with)
from biro_core.atmosphere import R_DRY_AIR as R_DRY  # J/(kg·K), dry air: one constant for model and altimetry
from biro_core.errors import BiroInputError

EARTH_R = 6_371_000.0  # m, mean Earth radius for local distances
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


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where mask is true."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


# ------------------------------------------------------------------------------------ barometer
def check_pressure(
    p: np.ndarray,
    t_s: np.ndarray,
    frozen_s: float = 3.0,
    max_rate_pa_s: float = 150.0,
    report: SourceReport | None = None,
) -> np.ndarray:
    """Mask of pressure samples fit to use.

    Refuses NaN, values outside the sensor's range, spikes (a step faster than `max_rate_pa_s`
    plus 5 Pa, i.e. ~12 m/s of climb: no road does that) and a *frozen* sensor — the same value
    repeated for longer than `frozen_s` (a live BME280 always shows its 0.2 Pa noise).
    """
    report = report if report is not None else SourceReport()
    p = np.asarray(p, float)
    ok = np.isfinite(p) & (p >= PRESSURE_RANGE_PA[0]) & (p <= PRESSURE_RANGE_PA[1])
    bad_range = np.isfinite(p) & ~ok
    if bad_range.any():
        i = int(np.flatnonzero(bad_range)[0])
        report.add(
            f"pressure_pa: {int(bad_range.sum())} values outside {PRESSURE_RANGE_PA[0]:.0f}.."
            f"{PRESSURE_RANGE_PA[1]:.0f} Pa refused (first {p[i]:.1f} Pa at t={t_s[i]:.1f} s)",
            int(bad_range.sum()),
        )
    idx = np.flatnonzero(ok)
    if idx.size > 1:
        # frozen: runs of exactly equal consecutive valid values lasting longer than frozen_s —
        # longer for a coarsely quantized logger (a 1 Pa step may truly not change for a while)
        steps = np.abs(np.diff(p[idx]))
        steps = steps[steps > 0]
        resolution = float(np.min(steps)) if steps.size else 0.0
        frozen_eff = frozen_s * max(1.0, resolution / 0.2)
        same = np.diff(p[idx]) == 0.0
        for a, b in _runs(same):
            i0, i1 = idx[a], idx[b]  # samples a..b (inclusive) all equal
            if t_s[i1] - t_s[i0] > frozen_eff:
                ok[i0 : i1 + 1] = False
                report.add(
                    f"pressure_pa frozen at {p[i0]:.2f} Pa from t={t_s[i0]:.1f} s to t={t_s[i1]:.1f} s "
                    f"({i1 - i0 + 1} samples): barometer ignored there",
                    int(i1 - i0 + 1),
                )
        # spikes: a jump faster than any road allows, against the last accepted sample
        idx = np.flatnonzero(ok)
        last = idx[0] if idx.size else 0
        spikes = []
        for i in idx[1:]:
            dt = max(t_s[i] - t_s[last], 1e-3)
            if abs(p[i] - p[last]) > max_rate_pa_s * dt + 5.0:
                # a step: keep refusing until values come back near the last good one, unless the
                # new level persists (>= 3 s): then it is the truth and we re-anchor on it.
                spikes.append(i)
                if len(spikes) >= 2 and t_s[i] - t_s[spikes[0]] >= 3.0 and _consistent(p, t_s, spikes):
                    report.add(
                        f"pressure_pa stepped by {p[spikes[0]] - p[last]:+.0f} Pa at t={t_s[spikes[0]]:.1f} s "
                        "and stayed: barometer re-anchored",
                        0,
                    )
                    for j in spikes:
                        ok[j] = True
                    last = i
                    spikes = []
                continue
            if spikes:
                _report_spikes(report, p, t_s, spikes, ok)
                spikes = []
            last = i
        if spikes:
            _report_spikes(report, p, t_s, spikes, ok)
    return ok


def _consistent(p: np.ndarray, t_s: np.ndarray, idx: list[int]) -> bool:
    v = p[idx]
    return float(np.max(v) - np.min(v)) < 150.0 * max(t_s[idx[-1]] - t_s[idx[0]], 1.0) * 0.2 + 10.0


def _report_spikes(report: SourceReport, p, t_s, spikes: list[int], ok: np.ndarray) -> None:
    for j in spikes:
        ok[j] = False
    report.add(
        f"pressure_pa: {len(spikes)} spike sample(s) from t={t_s[spikes[0]]:.1f} s ({p[spikes[0]]:.1f} Pa) refused",
        len(spikes),
    )


def baro_altitude(
    pressure_pa: np.ndarray,
    temp_c: np.ndarray | None,
    valid: np.ndarray | None = None,
    default_temp_c: float = 15.0,
) -> np.ndarray:
    """Barometric altitude (m) relative to the first valid sample, NaN where invalid.

    Hypsometric formula layer by layer: dh = (R_d·T̄/g)·ln(p_prev/p) with T̄ the mean of the two
    measured air temperatures (K), so a warm day stretches the height scale as the real
    atmosphere does (~0.37 %/K). Only differences matter: the absolute offset and the slow
    weather drift are the fusion's `baro_offset` state. Temperature gaps are filled from the
    nearest valid reading (then `default_temp_c`).
    """
    p = np.asarray(pressure_pa, float)
    ok = np.isfinite(p) if valid is None else (np.asarray(valid, bool) & np.isfinite(p))
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return out
    t = _fill_temperature(temp_c, p.shape[0], default_temp_c) + 273.15
    pv = p[idx]
    tv = t[idx]
    tm = 0.5 * (tv[1:] + tv[:-1])
    dh = (R_DRY * tm / G0) * np.log(pv[:-1] / pv[1:])
    out[idx] = np.concatenate([[0.0], np.cumsum(dh)])
    return out


def _fill_temperature(temp_c: np.ndarray | None, n: int, default: float) -> np.ndarray:
    if temp_c is None:
        return np.full(n, default)
    t = np.asarray(temp_c, float).copy()
    good = np.isfinite(t) & (t >= TEMP_RANGE_C[0]) & (t <= TEMP_RANGE_C[1])
    if not good.any():
        return np.full(n, default)
    i = np.arange(n)
    return np.interp(i, i[good], t[good])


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


def local_xy(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> tuple[np.ndarray, np.ndarray]:
    """East/north metres from (lat0, lon0), equirectangular (exact enough over a city ride)."""
    x = np.radians(lon - lon0) * EARTH_R * math.cos(math.radians(lat0))
    y = np.radians(lat - lat0) * EARTH_R
    return x, y


def gate_track(
    t_s: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    dist_m: np.ndarray,
    pdop: np.ndarray | None = None,
    margin_m: float = 25.0,
    slack: float = 1.3,
    confirm: int = 5,
    report: SourceReport | None = None,
) -> np.ndarray:
    """Mask of GNSS fixes consistent with the distance the wheels travelled.

    A fix more than `slack`·(wheel distance since the last accepted fix) + `margin_m` away from it
    is a jump (multipath, a cold start in the garage) and refused: sampling the DEM there would
    draw a cliff. If `confirm` consecutive refused fixes agree with each other, the old anchor
    was the wrong one and the track re-anchors on them.
    """
    report = report if report is not None else SourceReport()
    lat = np.asarray(lat, float)
    lon = np.asarray(lon, float)
    ok = np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    ok &= ~((lat == 0) & (lon == 0))  # "null island": a receiver without a fix
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return ok
    lat0, lon0 = float(lat[idx[0]]), float(lon[idx[0]])
    x, y = local_xy(lat, lon, lat0, lon0)
    anchor = idx[0]
    pending: list[int] = []
    events = 0
    first_t = None
    for i in idx[1:]:
        allowed = slack * (dist_m[i] - dist_m[anchor]) + margin_m
        jump = math.hypot(x[i] - x[anchor], y[i] - y[anchor])
        if jump <= allowed:
            if pending:
                events += 1
                for j in pending:
                    ok[j] = False
                pending = []
            anchor = i
            continue
        if first_t is None:
            first_t = t_s[i]
        pending.append(i)
        if len(pending) >= confirm:
            a = pending[0]
            span = slack * (dist_m[pending[-1]] - dist_m[a]) + margin_m
            if all(math.hypot(x[j] - x[a], y[j] - y[a]) <= span for j in pending):
                report.add(f"GNSS track re-anchored at t={t_s[a]:.1f} s ({jump:.0f} m from the old anchor)", 0)
                anchor = pending[-1]
                pending = []
    if pending:
        events += 1
        for j in pending:
            ok[j] = False
    n_bad = int(np.isfinite(lat).sum() - ok.sum())
    if n_bad:
        report.add(
            f"GNSS: {n_bad} fixes refused ({events} jump(s) off the wheel-odometry track, first at "
            f"t={first_t if first_t is not None else float('nan'):.1f} s, or invalid coordinates)",
            n_bad,
        )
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


def match_profile(
    lat: np.ndarray,
    lon: np.ndarray,
    dist_m: np.ndarray,
    prof_lat: np.ndarray,
    prof_lon: np.ndarray,
    prof_ele: np.ndarray,
    window_m: float = 150.0,
    max_offset_m: float = 30.0,
) -> np.ndarray:
    """Profile elevation at each track sample: nearest profile segment, searched along distance.

    Searching only within `window_m` of the expected position along the profile (wheel distance,
    scaled to the profile's length) keeps an out-and-back ride from matching the other leg of a
    looping profile. Samples farther than `max_offset_m` from the profile get NaN.
    """
    n = len(lat)
    out = np.full(n, np.nan)
    good = np.isfinite(lat) & np.isfinite(lon)
    pg = np.isfinite(prof_lat) & np.isfinite(prof_lon) & np.isfinite(prof_ele)
    if not good.any() or pg.sum() < 2:
        return out
    plat, plon, pele = prof_lat[pg], prof_lon[pg], prof_ele[pg]
    lat0, lon0 = float(plat[0]), float(plon[0])
    px, py = local_xy(plat, plon, lat0, lon0)
    seg = np.hypot(np.diff(px), np.diff(py))
    pd = np.concatenate([[0.0], np.cumsum(seg)])
    tx, ty = local_xy(lat, lon, lat0, lon0)
    dmax = float(np.nanmax(dist_m)) if np.isfinite(dist_m).any() else 0.0
    scale = pd[-1] / dmax if dmax > 0 else 1.0
    for i in np.flatnonzero(good):
        expect = dist_m[i] * scale
        cand = np.flatnonzero((pd[:-1] <= expect + window_m) & (pd[1:] >= expect - window_m))
        if cand.size == 0:
            cand = np.arange(len(seg))
        ax, ay = px[cand], py[cand]
        bx, by = px[cand + 1], py[cand + 1]
        vx, vy = bx - ax, by - ay
        L2 = np.maximum(vx * vx + vy * vy, 1e-9)
        u = np.clip(((tx[i] - ax) * vx + (ty[i] - ay) * vy) / L2, 0.0, 1.0)
        d2 = (ax + u * vx - tx[i]) ** 2 + (ay + u * vy - ty[i]) ** 2
        k = int(np.argmin(d2))
        if d2[k] <= max_offset_m**2:
            c = cand[k]
            out[i] = pele[c] + u[k] * (pele[c + 1] - pele[c])
    return out


class ProfileTracker:
    """Online twin of `match_profile`: follows the ride along an outside profile fix by fix.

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
        self.px, self.py = local_xy(lat[ok], lon[ok], self.lat0, self.lon0)
        self.ele = np.asarray(ele[ok], float)
        self.pd = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(self.px), np.diff(self.py)))])
        self.window_m = window_m
        self.max_offset_m = max_offset_m
        self.pos: float | None = None  # last matched position along the profile (m)
        self.dist_at_pos = 0.0

    def match(self, lat: float, lon: float, dist_m: float) -> float:
        """Profile elevation (m) at the fix, NaN if no segment within max_offset_m."""
        tx, ty = local_xy(np.array([lat]), np.array([lon]), self.lat0, self.lon0)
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
