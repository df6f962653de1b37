"""Offline elevation fusion of a whole ride: columns in, altitude and slope per row out.

The ride's columns become samples (barometer, GNSS fixes with the DEM and an outside profile at
their positions, GNSS altitude, an outside profile column, the accelerometer's slope), which are
fed row by row through `step.FusionStep`, the very step the live node uses: on the same samples
the causal output (`smooth=False`) is the node's. Offline the Rauch-Tung-Striebel smoother
(filterpy) then runs the filter backwards too. The state and its model are described in `step`.
Reported `slope` is rise over run, tan α = σ/√(1−σ²), positive uphill along travel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from biro_core.atmosphere import G0
from biro_core.geo import to_local_m
from biro_core.numerics import smooth_derivative
from biro_elevation import sources as S
from biro_elevation.step import (
    SOURCE_NAMES,
    SRC_ACCEL,
    SRC_BARO,
    SRC_DEM,
    SRC_GNSS,
    SRC_PROFILE,
    ElevationFilter,
    FusionConfig,
    FusionStep,
    dem_sigma,
    rise_over_run,
)

if TYPE_CHECKING:
    from biro_elevation.dem import DemSource

__all__ = [
    "SOURCE_NAMES", "SRC_ACCEL", "SRC_BARO", "SRC_DEM", "SRC_GNSS", "SRC_PROFILE", "ElevationFilter",
    "ElevationResult", "FusionConfig", "FusionStep", "accel_slope", "dem_sigma", "fuse_ride", "rise_over_run",
    "travelled_distance",
]


@dataclass
class ElevationResult:
    """Per-sample fused profile; arrays align with the ride's rows.

    `slope` is rise over run along travel (positive uphill); `slope_std`, `altitude_std_m` are 1σ.
    `sources` names the sources that contributed; `warnings` says what was lost and where.
    `measurements` holds each source's altitude per row (NaN where absent or refused) for plots.
    """

    distance_m: np.ndarray
    altitude_m: np.ndarray
    altitude_std_m: np.ndarray
    slope: np.ndarray
    slope_std: np.ndarray
    sources: list[str]
    warnings: list[str]
    baro_offset_m: np.ndarray | None = None
    measurements: dict[str, np.ndarray] = field(default_factory=dict)
    source_mask: np.ndarray | None = None  # bitmask per row of the sources accepted there


def travelled_distance(t_s: np.ndarray, speed: np.ndarray | None, cfg: FusionConfig, warnings: list[str]) -> np.ndarray:
    """Cumulative distance (m) from wheel speed, trapezoid; standstill and clock jumps handled."""
    n = len(t_s)
    if speed is None or not np.isfinite(speed).any():
        return np.full(n, np.nan)
    v = np.asarray(speed, float).copy()
    good = np.isfinite(v) & (v >= 0)
    if not good.any():  # only negative or infinite speeds: no distance from the wheels
        warnings.append("speed_mps: no finite value >= 0, wheel distance unknown")
        return np.full(n, np.nan)
    if (~good).any():
        i = np.arange(n)
        v = np.interp(i, i[good], v[good])
    v[v < cfg.standstill_mps] = 0.0
    dt = np.diff(t_s)
    big = dt > cfg.max_dt_s
    if big.any():
        k = int(np.flatnonzero(big)[0])
        warnings.append(
            f"t_s: {int(big.sum())} gap(s) longer than {cfg.max_dt_s:g} s (first {dt[k]:.1f} s at "
            f"t={t_s[k]:.1f} s): distance advanced by at most {cfg.max_dt_s:g} s of speed there"
        )
    dtc = np.clip(dt, 0.0, cfg.max_dt_s)
    ds = 0.5 * (v[1:] + v[:-1]) * dtc
    return np.concatenate([[0.0], np.cumsum(ds)])


def _gnss_distance(t_s, lat, lon, ok) -> np.ndarray:
    """Distance from accepted GNSS fixes, when the ride has no wheel speed."""
    n = len(t_s)
    d = np.zeros(n)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return d
    x, y = to_local_m(lat[idx], lon[idx], float(lat[idx[0]]), float(lon[idx[0]]))
    step = np.hypot(np.diff(x), np.diff(y))
    cum = np.concatenate([[0.0], np.cumsum(step)])
    return np.interp(np.arange(n), idx, cum)


def accel_slope(t_s: np.ndarray, speed: np.ndarray | None, accel: np.ndarray, cfg: FusionConfig) -> np.ndarray:
    """sin α = (a_long − dv/dt)/g per row while moving, NaN elsewhere.

    A forward accelerometer reads dv/dt + g·sin α (positive uphill along travel). The accelerometer
    and dv/dt come out of the same local polynomial fit over `accel_window_s` (the one the ride's
    acceleration uses, `numerics.smooth_derivative`), so their lags match: a mismatch would turn
    every acceleration into a false slope."""
    n = len(t_s)
    out = np.full(n, np.nan)
    if speed is None or n < 3:
        return out
    i = np.arange(n)
    v_ok, a_ok = np.isfinite(speed), np.isfinite(accel)
    if v_ok.sum() < 3 or a_ok.sum() < 3:
        return out
    v = np.interp(i, i[v_ok], speed[v_ok])
    a = np.interp(i, i[a_ok], accel[a_ok])
    v_s, dvdt = smooth_derivative(t_s, v, cfg.accel_window_s)
    a_s, _ = smooth_derivative(t_s, a, cfg.accel_window_s)
    moving = a_ok & v_ok & (v_s > cfg.accel_min_speed_mps)
    out[moving] = (a_s[moving] - dvdt[moving]) / G0
    return out


def _col(columns: dict[str, np.ndarray], name: str) -> np.ndarray | None:
    a = columns.get(name)
    if a is None:
        return None
    a = np.asarray(a, float)
    return a if np.isfinite(a).any() else None


def _fresh(*cols: np.ndarray) -> np.ndarray:
    """Rows holding a *new* sample: finite and different from the previous finite row.

    Logs assembled from a bus (candump, bags) repeat each sensor's last value on every row (the
    50 Hz motor frames set the row rate): fusing a 1 Hz fix 50 times would count it 50 times.
    """
    n = len(cols[0])
    ok = np.ones(n, bool)
    for c in cols:
        ok &= np.isfinite(c)
    idx = np.flatnonzero(ok)
    fresh = np.zeros(n, bool)
    if idx.size:
        changed = np.zeros(idx.size, bool)
        changed[0] = True
        for c in cols:
            changed[1:] |= np.diff(c[idx]) != 0
        fresh[idx[changed]] = True
    return fresh


def _every(dist: np.ndarray, step_m: float) -> np.ndarray:
    """Rows where the travelled distance enters a new `step_m` bin (the first row included)."""
    d = np.nan_to_num(np.asarray(dist, float))
    b = np.floor(d / step_m)
    out = np.ones(len(d), bool)
    out[1:] = b[1:] != b[:-1]
    return out


def _held_note(name: str, col: np.ndarray, fresh: np.ndarray, warnings: list[str]) -> None:
    n = int(np.isfinite(col).sum())
    k = int(fresh.sum())
    if n and k < 0.5 * n:
        warnings.append(
            f"{name}: {n - k} of {n} rows repeat the previous value (sample-and-hold log): "
            f"only the {k} new samples fused"
        )




@dataclass
class _RideSamples:
    """A ride's columns as per-row samples for `FusionStep`; NaN (or False) where a row has none."""

    t: np.ndarray
    dist: np.ndarray
    temp_c: np.ndarray  # air temperature at each row: the last valid reading so far (15 °C before any)
    pressure: np.ndarray | None
    fix: np.ndarray  # rows holding a new GNSS fix
    lat: np.ndarray | None
    lon: np.ndarray | None
    alt: np.ndarray | None
    pdop: np.ndarray  # the last valid pDOP so far (NaN before any), as the node holds it
    profile: np.ndarray | None  # outside profile column (new values, and again every profile_every_m)
    accel: np.ndarray | None  # accelerometer slope, sin α
    tracker: S.ProfileTracker | None = None  # a GPX profile, matched at each accepted fix


@dataclass
class _Trace:
    """The causal filter at every row that moved it (`rows`), with the transitions for the smoother."""

    rows: np.ndarray
    X: np.ndarray
    P: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    mask: np.ndarray
    meas: dict[str, np.ndarray] = field(default_factory=dict)


def fuse_ride(
    columns: dict[str, np.ndarray],
    dem: DemSource | None = None,
    smooth: bool = True,
    cfg: FusionConfig | None = None,
    profile: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> ElevationResult:
    """Altitude and slope of a ride from whatever it has (contract §5), never raising on bad data.

    Uses `pressure_pa` (+ `ambient_temp_c`), `lat_deg`/`lon_deg` with `dem`, `gnss_alt_m` (+ `pdop`),
    `elevation_m` (outside profile), `accel_long_mps2`; distance from `speed_mps` (else the GNSS
    track). `profile` (lat, lon, ele arrays, e.g. `sources.read_gpx` of a route planner's GPX) is
    followed along the accepted GNSS fixes (`sources.ProfileTracker`, as the node does) and fused
    like `elevation_m`. Missing or refused sources become `warnings`; a ride with none at all returns
    NaN altitude and an empty `sources` list. `smooth` runs the RTS smoother (offline); False gives
    the causal filter, sample for sample the node's.
    """
    cfg = cfg or FusionConfig()
    warnings: list[str] = []
    t = _time_axis(columns, warnings)
    if t is None:
        n = len(next(iter(columns.values()))) if columns else 0
        nan = np.full(n, np.nan)
        return ElevationResult(nan, nan, nan, nan, nan, [], ["no t_s column: nothing fused"])
    smp = _samples(columns, t, cfg, profile, warnings)
    absolute = _has_absolute_source(smp, dem, cfg)
    if not absolute and (smp.pressure is not None or smp.accel is not None):
        warnings.append("no absolute source (DEM, GNSS, profile): altitude relative to the ride start")
    seen = len(dem.issues) if dem is not None else 0  # report only this ride's DEM issues (the source is shared)
    step = FusionStep(cfg, absolute=absolute, dem=dem, profile=smp.tracker)
    if step.dem_sampler is not None and smp.lat is not None and smp.lon is not None:
        f = smp.fix & np.isfinite(smp.lat) & np.isfinite(smp.lon)
        step.dem_sampler.prefetch(smp.lat[f], smp.lon[f], smp.pdop[f])
    trace = _run(step, smp)
    warnings.extend(_step_warnings(step, smp, dem, seen, profile is not None))
    n = len(t)
    if not len(trace.rows):
        nan = np.full(n, np.nan)
        warnings.append("no elevation source usable: altitude and slope unknown")
        return ElevationResult(smp.dist, nan, nan, nan, nan, [], warnings, nan, trace.meas, trace.mask)
    if smooth and len(trace.rows) > 1:
        trace.X, trace.P, _, _ = step.f.kf.rts_smoother(trace.X, trace.P, trace.F, trace.Q)
    return _per_row(trace, smp.dist, step.used, warnings)


def _time_axis(columns: dict[str, np.ndarray], warnings: list[str]) -> np.ndarray | None:
    """t_s with missing times interpolated and never running backwards (None: no t_s at all)."""
    t = _col(columns, "t_s")
    if t is None:
        return None
    good = np.isfinite(t)
    if not good.all():
        i = np.arange(len(t))
        t = np.interp(i, i[good], t[good])
        warnings.append(f"t_s: {int((~good).sum())} missing times interpolated")
    return np.maximum.accumulate(t)


def _samples(
    columns: dict[str, np.ndarray],
    t: np.ndarray,
    cfg: FusionConfig,
    profile: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    warnings: list[str],
) -> _RideSamples:
    """Every source's samples per row, with a warning for each source that is missing or held."""
    n = len(t)
    lat, lon, alt = _col(columns, "lat_deg"), _col(columns, "lon_deg"), _col(columns, "gnss_alt_m")
    dist = _distance(columns, t, lat, lon, cfg, warnings)
    fix = _fix_rows(lat, lon, alt, n, warnings)
    pdop = _col(columns, "pdop")
    if alt is not None and pdop is None:
        warnings.append("pdop missing: GNSS altitude weighted as acceptable (pDOP 5)")
    tracker = None
    if profile is not None:
        try:
            tracker = S.ProfileTracker(*profile)
        except S.BiroInputError as exc:
            warnings.append(f"outside profile: {exc}, unused")
    return _RideSamples(
        t=t,
        dist=dist,
        temp_c=S.hold_temperature(_col(columns, "ambient_temp_c"), n),
        pressure=_pressure(columns, warnings),
        fix=fix,
        lat=lat,
        lon=lon,
        alt=alt,
        pdop=S.hold_last(pdop, n, None if pdop is None else np.isfinite(pdop) & (pdop > 0)),
        profile=_profile_column(columns, dist, cfg),
        accel=_accel(columns, t, cfg, warnings),
        tracker=tracker,
    )


def _distance(columns, t, lat, lon, cfg: FusionConfig, warnings: list[str]) -> np.ndarray:
    """Travelled distance: wheel speed, else the GNSS track, else zero (no slope then)."""
    dist = travelled_distance(t, _col(columns, "speed_mps"), cfg, warnings)
    if np.isfinite(dist).all():
        return dist
    if lat is not None and lon is not None:
        warnings.append("speed_mps missing: distance from the GNSS track")
        return _gnss_distance(t, lat, lon, np.isfinite(lat) & np.isfinite(lon))
    warnings.append("no speed_mps and no GNSS track: distance unknown, slope cannot be estimated")
    return np.zeros(len(t))


def _fix_rows(lat, lon, alt, n: int, warnings: list[str]) -> np.ndarray:
    """Rows holding a new GNSS fix (a bus log repeats the last one on every row)."""
    if lat is not None and lon is not None:
        fresh = _fresh(lat, lon)
        _held_note("lat_deg/lon_deg", lat, fresh, warnings)
        return fresh
    if alt is not None:
        return _fresh(alt)
    return np.zeros(n, bool)


def _pressure(columns: dict[str, np.ndarray], warnings: list[str]) -> np.ndarray | None:
    p = _col(columns, "pressure_pa")
    if p is None:
        warnings.append("pressure_pa missing: no barometer, slope from absolute sources only (noisier)")
        return None
    if _col(columns, "ambient_temp_c") is None:
        warnings.append("ambient_temp_c missing: barometric altitude with 15 °C standard air")
    _held_note("pressure_pa", p, _fresh(p), warnings)
    return p


def _profile_column(columns: dict[str, np.ndarray], dist: np.ndarray, cfg: FusionConfig) -> np.ndarray | None:
    """An outside profile says something per metre of road, not per row: a new value, or the same
    value again once the car has moved on (a flat stretch keeps holding the altitude down)."""
    e = _col(columns, "elevation_m")
    if e is None:
        return None
    return np.where(_fresh(e) | _every(dist, cfg.profile_every_m), e, np.nan)


def _accel(columns: dict[str, np.ndarray], t: np.ndarray, cfg: FusionConfig, warnings: list[str]) -> np.ndarray | None:
    acc = _col(columns, "accel_long_mps2")
    if acc is None:
        return None
    z = accel_slope(t, _col(columns, "speed_mps"), acc, cfg)
    if not np.isfinite(z).any():
        warnings.append("accel_long_mps2: no sample while moving (or no speed_mps): accelerometer unused")
        return None
    return z


def _has_absolute_source(smp: _RideSamples, dem: DemSource | None, cfg: FusionConfig) -> bool:
    """Will any source give absolute altitude? If none, the barometer offset is pinned at 0 (relative)."""
    if smp.profile is not None and np.isfinite(smp.profile).any():
        return True
    fix = smp.fix
    if smp.alt is not None:
        sd = S.gnss_sigma(smp.pdop[fix], int(fix.sum()), cfg.gnss_base_m, cfg.gnss_max_pdop)
        if (np.isfinite(smp.alt[fix]) & np.isfinite(sd)).any():
            return True
    if smp.lat is None or smp.lon is None or not fix.any():
        return False
    return smp.tracker is not None or (dem is not None and np.isfinite(dem.lookup(smp.lat[fix], smp.lon[fix])).any())


def _run(step: FusionStep, smp: _RideSamples) -> _Trace:
    """Feed every row's samples to the step (`_feed_row`); keep the state of each row that moved the filter."""
    n = len(smp.t)
    cand = smp.fix.copy()
    for col in (smp.pressure, smp.profile, smp.accel):
        if col is not None:
            cand |= np.isfinite(col)
    idx = np.flatnonzero(cand)
    k = len(idx)
    X, P = np.zeros((k, 3, 1)), np.zeros((k, 3, 3))
    F, Q = np.tile(np.eye(3), (k, 1, 1)), np.zeros((k, 3, 3))
    rows = np.zeros(k, int)
    mask = np.zeros(n, np.uint8)
    offered = {src: np.full(n, np.nan) for src in SOURCE_NAMES}
    row = _RowLists.of(smp)
    m = 0
    for i in idx.tolist():
        changes, predicts = step.changes, step.predicts
        step.offered, step.accepted = {}, 0
        _feed_row(step, row, i)
        for src, z in step.offered.items():
            offered[src][i] = z
        mask[i] = step.accepted
        if step.changes > changes and step.f.initialized:
            rows[m] = i
            X[m], P[m] = step.f.kf.x, step.f.kf.P
            if step.predicts > predicts:  # else the identity: the row only updated
                F[m], Q[m] = step.f.last_F, step.f.last_Q
            m += 1
    return _Trace(rows[:m], X[:m], P[:m], F[:m], Q[:m], mask, _measurements(offered, smp))


@dataclass
class _RowLists:
    """The samples as Python lists (row access in the loop is ten times faster than numpy's)."""

    t: list
    d: list
    temp: list
    pdop: list
    fix: list
    p: list | None
    e: list | None
    a: list | None
    lat: list
    lon: list
    alt: list

    @classmethod
    def of(cls, smp: _RideSamples) -> _RowLists:
        nan = [float("nan")] * len(smp.t)

        def lst(col):
            return col.tolist() if col is not None else None

        return cls(
            smp.t.tolist(), smp.dist.tolist(), smp.temp_c.tolist(), smp.pdop.tolist(), smp.fix.tolist(),
            lst(smp.pressure), lst(smp.profile), lst(smp.accel),
            lst(smp.lat) or nan, lst(smp.lon) or nan, lst(smp.alt) or nan,
        )


def _feed_row(step: FusionStep, r: _RowLists, i: int) -> None:
    """One row in the order the node meets it: profile, fix (profile, DEM, GNSS), barometer, accelerometer."""
    t, d = r.t[i], r.d[i]
    if r.e is not None and r.e[i] == r.e[i]:
        step.profile_value(t, d, r.e[i])
    if r.fix[i]:
        step.fix(t, d, r.lat[i], r.lon[i], r.alt[i], r.pdop[i])
    if r.p is not None and r.p[i] == r.p[i]:
        step.temperature(r.temp[i])
        step.pressure(t, d, r.p[i])
    if r.a is not None and r.a[i] == r.a[i]:
        step.accel(t, d, r.a[i])


def _measurements(offered: dict[int, np.ndarray], smp: _RideSamples) -> dict[str, np.ndarray]:
    """Each source's altitude per row for the plots (NaN where absent or refused by its checks)."""
    meas = {"barometer": offered[SRC_BARO]} if smp.pressure is not None else {}
    if np.isfinite(offered[SRC_DEM]).any():
        meas["dem"] = offered[SRC_DEM]
    if smp.alt is not None:
        meas["gnss_all"] = np.where(smp.fix, smp.alt, np.nan)  # every new fix's altitude, refused ones included
        meas["gnss"] = offered[SRC_GNSS]
    if smp.profile is not None or smp.tracker is not None:
        meas["profile"] = offered[SRC_PROFILE]
    return meas


def _step_warnings(step: FusionStep, smp: _RideSamples, dem: DemSource | None, seen: int, gpx: bool) -> list[str]:
    """What the step refused or could not use, source by source, with the time it began."""
    out = list(step.track.finish().messages) if smp.fix.any() and smp.lat is not None else []
    out.extend(step.baro.finish().messages)
    if dem is not None:
        out.extend(_dem_warnings(step, dem, seen))
    tally = step.fixes
    if tally.gnss_refused:
        out.append(
            f"GNSS: {tally.gnss_refused} altitudes refused (pDOP > {step.cfg.gnss_max_pdop:g} or "
            f"off-track fix), first at t={tally.gnss_first_t:.1f} s"
        )
    if gpx and step.profile is not None:
        out.extend(_profile_warnings(step))
    out.extend(step.events())
    return out


def _dem_warnings(step: FusionStep, dem: DemSource, seen: int) -> list[str]:
    tally = step.fixes
    if step.track.anchor is None:
        return ["DEM given but the ride has no usable lat_deg/lon_deg: DEM unused"]
    out = []
    if tally.dem_missing:
        out.append(
            f"DEM: {tally.dem_missing} track points without height ({', '.join(sorted(tally.dem_kinds))}; "
            f"tiles {', '.join(sorted(tally.dem_tiles)[:6])}) from t={tally.dem_first_t:.1f} s"
        )
    return out + [f"DEM: {m}" for m in dem.issues[seen:]]


def _profile_warnings(step: FusionStep) -> list[str]:
    tally = step.fixes
    if step.track.anchor is None:
        return ["outside profile given but the ride has no usable GNSS track to match it: unused"]
    if not tally.profile_matched:
        return ["outside profile: no point within reach of the GNSS track, unused"]
    if tally.profile_unmatched:
        return [f"outside profile: {tally.profile_unmatched} fixes farther than 30 m from it, unmatched"]
    return []


def _per_row(trace: _Trace, dist: np.ndarray, used: list[str], warnings: list[str]) -> ElevationResult:
    """Every row from the filter state at or before it (the first state for rows before any), its
    altitude moved along the slope by the distance travelled since."""
    n, rows, X, P = len(dist), trace.rows, trace.X, trace.P
    a = np.clip(np.searchsorted(rows, np.arange(n), side="right") - 1, 0, len(rows) - 1)
    sv = X[a, 1, 0]
    h = X[a, 0, 0] + sv * np.maximum(dist - dist[rows[a]], 0.0)
    h_sd = np.sqrt(np.maximum(P[a, 0, 0], 0))
    s_sd = np.sqrt(np.maximum(P[a, 1, 1], 0))
    slope = rise_over_run(sv)
    slope_sd = s_sd / (1.0 - np.minimum(sv * sv, 0.36)) ** 1.5
    return ElevationResult(
        dist, h, h_sd, np.asarray(slope), slope_sd, used, warnings, X[a, 2, 0], trace.meas, trace.mask
    )
