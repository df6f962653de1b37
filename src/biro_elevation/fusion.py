"""Kalman fusion of barometer, DEM, GNSS altitude and outside profiles into altitude and slope.

State along travelled distance s (m): x = [h, σ, b]
  h  road altitude (m, the DEM's datum),
  σ  dh/ds, rise per metre travelled (sine of the road angle; positive uphill along travel),
  b  barometer offset (m): baro altitude − h, the unknown reference plus slow weather drift.
Transition over one sample (ds m, dt s): h += σ·ds; σ random walk in distance (the road bends
up and down over tens of metres); b random walk in *time* (weather does not care whether we
move). At standstill ds = 0, so h and σ stand still and every barometer wiggle goes to b: the
slope cannot blow up. Measurements: barometer h + b; DEM, GNSS altitude and the outside profile
h, each with its own noise, all innovation-gated; a longitudinal accelerometer (`accel_long_mps2`,
which reads dv/dt + g·sin α) measures σ = (a − dv/dt)/g directly while the car moves: it sees the
short hills a coarse profile misses, and the absolute sources hold its mounting bias at bay.
Offline the Rauch-Tung-Striebel smoother (filterpy) runs the filter backwards too; online the node
uses `ElevationFilter` step by step.
Reported `slope` is rise over run, tan α = σ/√(1−σ²), positive uphill along travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from filterpy.kalman import KalmanFilter

from biro_core.atmosphere import G0
from biro_core.numerics import smooth_derivative
from biro_elevation import sources as S

if TYPE_CHECKING:
    from biro_elevation.dem import DemSource

SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE, SRC_ACCEL = 1, 2, 4, 8, 16
SOURCE_NAMES = {
    SRC_BARO: "barometer", SRC_DEM: "dem", SRC_GNSS: "gnss", SRC_PROFILE: "profile", SRC_ACCEL: "accelerometer"
}
_H_BARO = np.array([[1.0, 0.0, 1.0]])
_H_ABS = np.array([[1.0, 0.0, 0.0]])
_H_SLOPE = np.array([[0.0, 1.0, 0.0]])


def _inv(m: np.ndarray) -> np.ndarray:
    """filterpy calls inv on the 1x1 innovation covariance every update: skip LAPACK for that."""
    return 1.0 / m if m.shape == (1, 1) else np.linalg.inv(m)


@dataclass
class FusionConfig:
    """Noise models and gates; every field is a node parameter of the same name (elevation.yaml)."""

    sigma_baro_m: float = 0.01  # effective white noise of one baro altitude (BME280: 0.2 Pa = 1.7 cm)
    baro_drift_m_per_sqrt_s: float = 0.006  # random walk of b (weather); absolute sources fix the rest
    slope_change_per_sqrt_m: float = 0.003  # random walk of σ per √m travelled
    alt_jitter_m_per_sqrt_m: float = 0.0  # extra h random walk per √m (kerbs, ramps the slope misses)
    sigma_dem_m: float = 1.5  # DEM post error incl. road vs terrain (SRTM on roads: 1-3 m)
    dem_pos_sigma_per_pdop_m: float = 1.0  # horizontal GNSS error per unit pDOP (DEM noise × gradient)
    dem_gradient_step_m: float = 15.0  # finite-difference step for the terrain gradient
    gnss_base_m: float = 2.5  # GNSS altitude 1σ per unit pDOP
    gnss_max_pdop: float = 7.0  # above: GNSS altitude rejected (paper §3.1.2: > 7 poor)
    sigma_profile_m: float = 1.5  # outside (route planner) profile error
    profile_every_m: float = 10.0  # an unchanged profile value is fused again after this distance
    sigma_accel_slope: float = 0.03  # 1σ of one accelerometer slope sample (10 Hz; vibration, pitch)
    accel_window_s: float = 2.0  # accelerometer and wheel speed smoothed alike over this (as the ride's dv/dt)
    accel_min_speed_mps: float = 1.0  # below: pitch on braking and creeping swamps the slope
    gate_sigma: float = 4.0  # innovation gate, in standard deviations of the innovation
    baro_gate_floor_m: float = 2.0  # baro refused only beyond this too (spikes are caught earlier)
    gnss_reanchor_after_s: float = 60.0  # GNSS may re-anchor only this long after the last DEM/profile
    gate_reset: int = 20  # consecutive refusals after which a source is believed again
    init_slope_std: float = 0.08  # prior slope uncertainty (a steep city street)
    init_alt_std_m: float = 100.0  # prior on h and b when no source has spoken yet
    standstill_mps: float = 0.05  # below: the car stands (brakes hold), ds = 0
    standstill_baro_m_per_sqrt_s: float = 0.05  # extra b random walk while standing (see transition)
    stop_reopen_s: float = 5.0  # after a stop this long the car may drive off another way (U-turn)
    max_dt_s: float = 2.0  # longer gaps advance distance by at most this much time (clock jumps)
    frozen_baro_s: float = 3.0  # identical pressure readings longer than this: frozen sensor
    track_margin_m: float = 25.0  # GNSS fix farther than wheel distance + this from the last: a jump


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


def rise_over_run(sine: np.ndarray | float) -> np.ndarray | float:
    """tan α from sin α (state σ = dh/ds along the road)."""
    s = np.clip(sine, -0.6, 0.6)
    return s / np.sqrt(1.0 - s * s)


class ElevationFilter:
    """The online filter: `predict(dt, ds)` then `update(source, z, sigma)` per measurement.

    `absolute=False` pins b = 0 (no source will ever give absolute altitude): the altitude is then
    relative to the first barometer reading and the barometer alone carries the slope.
    """

    def __init__(self, cfg: FusionConfig | None = None, absolute: bool = True):
        self.cfg = cfg or FusionConfig()
        self.absolute = absolute
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.inv = _inv
        kf.x = np.zeros((3, 1))
        a = self.cfg.init_alt_std_m**2
        kf.P = np.diag([a, self.cfg.init_slope_std**2, a if absolute else 1e-12])
        self.kf = kf
        self.initialized = False
        self.absolute_seen = False  # the first absolute altitude is taken whatever the baro said
        self.refused = {k: 0 for k in SOURCE_NAMES}  # consecutive refusals per source
        self.rejected_total = {k: 0 for k in SOURCE_NAMES}
        self.accepted_total = {k: 0 for k in SOURCE_NAMES}
        self.events: list[str] = []
        self.last_F = np.eye(3)
        self.last_Q = np.zeros((3, 3))
        self.stopped_s = 0.0  # time at standstill so far
        self.last_abs_t = -math.inf  # last accepted DEM or profile sample (s)

    def transition(self, dt: float, ds: float) -> tuple[np.ndarray, np.ndarray]:
        c = self.cfg
        F = np.array([[1.0, ds, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        q = c.slope_change_per_sqrt_m**2
        Q = np.zeros((3, 3))
        Q[0, 0] = q * ds**3 / 3.0 + c.alt_jitter_m_per_sqrt_m**2 * ds
        Q[0, 1] = Q[1, 0] = q * ds**2 / 2.0
        Q[1, 1] = q * ds
        # b wanders with the weather; standing, the barometer can tell nothing about h (it cannot
        # change), so b takes every wiggle (doors, HVAC, drift) instead of h and, through their
        # correlation, the slope
        q_b = c.baro_drift_m_per_sqrt_s**2 + (c.standstill_baro_m_per_sqrt_s**2 if ds <= 0.0 else 0.0)
        Q[2, 2] = q_b * dt
        return F, Q

    def predict(self, dt: float, ds: float) -> None:
        """Advance by dt seconds and ds ≥ 0 metres travelled."""
        F, Q = self.transition(max(dt, 0.0), max(ds, 0.0))
        if ds <= 0.0:
            self.stopped_s += max(dt, 0.0)
        else:
            if self.stopped_s >= self.cfg.stop_reopen_s:
                # driving off after a real stop: the direction of travel may have turned (a U-turn
                # flips the slope's sign), so the slope is re-opened to its prior uncertainty
                Q[1, 1] += self.cfg.init_slope_std**2
            self.stopped_s = 0.0
        self.last_F, self.last_Q = F, Q
        if self.initialized:
            self.kf.predict(F=F, Q=Q)

    def update(self, src: int, z: float, sigma: float, t: float | None = None) -> bool:
        """Fuse one altitude measurement (m) of source `src` with 1σ `sigma`; False if refused."""
        if not (math.isfinite(z) and math.isfinite(sigma) and sigma > 0):
            return False
        kf = self.kf
        H = _H_BARO if src == SRC_BARO else _H_SLOPE if src == SRC_ACCEL else _H_ABS
        if not self.initialized:
            # start at the first measurement so the numbers stay well conditioned (a slope
            # measurement starts the altitude at 0: relative until an absolute source speaks)
            kf.x[0, 0] = 0.0 if src == SRC_ACCEL else z
            kf.x[1, 0] = z if src == SRC_ACCEL else kf.x[1, 0]
            kf.x[2, 0] = 0.0
            self.initialized = True
        R = np.array([[sigma * sigma]])
        y = z - float((H @ kf.x)[0, 0])
        s = float((H @ kf.P @ H.T)[0, 0]) + sigma * sigma
        first_abs = src not in (SRC_BARO, SRC_ACCEL) and not self.absolute_seen
        if first_abs:
            self.absolute_seen = True
            if y * y > s:  # widen h (and b) so the first absolute reading sets the level
                kf.P[0, 0] += y * y
                if self.absolute:
                    kf.P[2, 2] += y * y
        elif y * y > max((self.cfg.gate_sigma**2) * s, self._floor2(src)):
            self.refused[src] += 1
            self.rejected_total[src] += 1
            if self.refused[src] < self.cfg.gate_reset:
                return False
            if src == SRC_GNSS and t is not None and t - self.last_abs_t < self.cfg.gnss_reanchor_after_s:
                # GNSS errors last minutes (multipath): never let it overrule a DEM or profile
                # that agreed recently — keep refusing it
                self.refused[src] = 0
                return False
            # the source disagrees for a long time: our state is what is wrong — widen and accept
            where = f" at t={t:.1f} s" if t is not None else ""
            self.events.append(
                f"{SOURCE_NAMES[src]} disagreed by {y:+.1f} m for {self.refused[src]} samples{where}: "
                "state re-anchored on it"
            )
            if src == SRC_BARO:
                kf.P[2, 2] += y * y
            elif src == SRC_ACCEL:
                kf.P[1, 1] += y * y
            else:
                kf.P[0, 0] += y * y
                if self.absolute:
                    kf.P[2, 2] += y * y
            self.rejected_total[src] -= 1
        self.refused[src] = 0
        self.accepted_total[src] += 1
        if src in (SRC_DEM, SRC_PROFILE) and t is not None:
            self.last_abs_t = t
        kf.update(np.array([[z]]), R=R, H=H)
        return True

    def _floor2(self, src: int) -> float:
        return self.cfg.baro_gate_floor_m**2 if src == SRC_BARO else 0.0

    # convenience for the node
    @property
    def altitude(self) -> tuple[float, float]:
        return float(self.kf.x[0, 0]), math.sqrt(max(self.kf.P[0, 0], 0.0))

    @property
    def slope(self) -> tuple[float, float]:
        """(rise over run, 1σ), positive uphill along travel."""
        s = float(self.kf.x[1, 0])
        sd = math.sqrt(max(self.kf.P[1, 1], 0.0))
        k = 1.0 / (1.0 - min(s * s, 0.36)) ** 1.5  # d tan/d sin
        return float(rise_over_run(s)), sd * k


# ------------------------------------------------------------------------------------ offline
def dem_sigma(dem: DemSource, lat: np.ndarray, lon: np.ndarray, pdop: np.ndarray, cfg: FusionConfig) -> np.ndarray:
    """1σ (m) of the DEM height at GNSS positions: post error ⊕ terrain gradient × position error.

    On a hillside a few metres of horizontal GNSS error move the DEM sample up or down the slope;
    on the flat they do not matter. Position error = `dem_pos_sigma_per_pdop_m`·pDOP (pDOP 5 when
    unknown).
    """
    step = cfg.dem_gradient_step_m
    dlat = step / S.EARTH_R * 180 / math.pi
    lat = np.atleast_1d(np.asarray(lat, float))
    lon = np.atleast_1d(np.asarray(lon, float))
    dlon = dlat / max(math.cos(math.radians(float(np.nanmean(lat)))), 0.1)
    gy = (dem.lookup(lat + dlat, lon) - dem.lookup(lat - dlat, lon)) / (2 * step)
    gx = (dem.lookup(lat, lon + dlon) - dem.lookup(lat, lon - dlon)) / (2 * step)
    grad = np.hypot(np.nan_to_num(gx), np.nan_to_num(gy))
    pd = np.atleast_1d(np.asarray(pdop, float))
    pd = np.where(np.isfinite(pd), pd, 5.0)
    s_pos = cfg.dem_pos_sigma_per_pdop_m * np.maximum(pd, 1.0)
    return np.sqrt(cfg.sigma_dem_m**2 + (s_pos * grad) ** 2)


def travelled_distance(t_s: np.ndarray, speed: np.ndarray | None, cfg: FusionConfig, warnings: list[str]) -> np.ndarray:
    """Cumulative distance (m) from wheel speed, trapezoid; standstill and clock jumps handled."""
    n = len(t_s)
    if speed is None or not np.isfinite(speed).any():
        return np.full(n, np.nan)
    v = np.asarray(speed, float).copy()
    good = np.isfinite(v) & (v >= 0)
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
    x, y = S.local_xy(lat[idx], lon[idx], float(lat[idx[0]]), float(lon[idx[0]]))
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


def fuse_ride(
    columns: dict[str, np.ndarray],
    dem: DemSource | None = None,
    smooth: bool = True,
    cfg: FusionConfig | None = None,
    profile: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> ElevationResult:
    """Altitude and slope of a ride from whatever it has (contract §5), never raising on bad data.

    Uses `pressure_pa` (+ `ambient_temp_c`), `lat_deg`/`lon_deg` with `dem`, `gnss_alt_m` (+ `pdop`),
    `elevation_m` (outside profile); distance from `speed_mps` (else the GNSS track). `profile`
    (lat, lon, ele arrays, e.g. `sources.read_gpx` of a route planner's GPX) is matched to the
    accepted GNSS fixes by nearest point along distance and fused like `elevation_m`. Missing or
    refused sources become `warnings`; a ride with none at all returns NaN altitude and an empty
    `sources` list. `smooth` runs the RTS smoother (offline); False gives the causal filter.
    """
    cfg = cfg or FusionConfig()
    warnings: list[str] = []
    t = _col(columns, "t_s")
    if t is None:
        n = len(next(iter(columns.values()))) if columns else 0
        nan = np.full(n, np.nan)
        return ElevationResult(nan, nan, nan, nan, nan, [], ["no t_s column: nothing fused"])
    n = len(t)
    t = np.where(np.isfinite(t), t, np.nan)
    if not np.isfinite(t).all():
        i = np.arange(n)
        g = np.isfinite(t)
        t = np.interp(i, i[g], t[g])
        warnings.append(f"t_s: {int((~g).sum())} missing times interpolated")
    t = np.maximum.accumulate(t)

    lat, lon = _col(columns, "lat_deg"), _col(columns, "lon_deg")
    pdop = _col(columns, "pdop")
    dist = travelled_distance(t, _col(columns, "speed_mps"), cfg, warnings)
    track_ok = np.zeros(n, bool)
    if lat is not None and lon is not None:
        if not np.isfinite(dist).all():
            rough = np.isfinite(lat) & np.isfinite(lon)
            dist = _gnss_distance(t, lat, lon, rough)
            warnings.append("speed_mps missing: distance from the GNSS track")
        rep = S.SourceReport()
        new_fix = _fresh(lat, lon)
        _held_note("lat_deg/lon_deg", lat, new_fix, warnings)
        lat_n = np.where(new_fix, lat, np.nan)
        track_ok = S.gate_track(t, lat_n, lon, dist, pdop, margin_m=cfg.track_margin_m, report=rep)
        warnings.extend(rep.messages)
    if not np.isfinite(dist).all():
        dist = np.zeros(n)
        warnings.append("no speed_mps and no GNSS track: distance unknown, slope cannot be estimated")

    meas: dict[str, np.ndarray] = {}
    sig: dict[int, np.ndarray] = {}
    zs: dict[int, np.ndarray] = {}

    # barometer
    p = _col(columns, "pressure_pa")
    if p is not None:
        rep = S.SourceReport()
        ok = S.check_pressure(p, t, frozen_s=cfg.frozen_baro_s, report=rep)
        warnings.extend(rep.messages)
        temp = _col(columns, "ambient_temp_c")
        if temp is None:
            warnings.append("ambient_temp_c missing: barometric altitude with 15 °C standard air")
        z = S.baro_altitude(p, temp, ok)
        new_p = _fresh(p)
        _held_note("pressure_pa", p, new_p, warnings)
        z = np.where(new_p, z, np.nan)
        zs[SRC_BARO], sig[SRC_BARO] = z, np.full(n, cfg.sigma_baro_m)
        meas["barometer"] = z
    else:
        warnings.append("pressure_pa missing: no barometer, slope from absolute sources only (noisier)")

    # DEM along the accepted GNSS track
    if dem is not None and track_ok.any():
        from biro_elevation import dem as D

        la, lo = lat[track_ok], lon[track_ok]
        seen = len(dem.issues)  # report only what this ride's lookups found (the source is shared)
        h, reason = dem.lookup_detailed(la, lo)
        z = np.full(n, np.nan)
        z[track_ok] = h
        miss = reason != D.OK
        if miss.any():
            idx = np.flatnonzero(track_ok)[miss]
            tiles = sorted({D.tile_name(a, b) for a, b in zip(lat[idx], lon[idx], strict=True)})
            kinds = sorted({D.REASONS[int(r)] for r in reason[miss]})
            warnings.append(
                f"DEM: {int(miss.sum())} track points without height ({', '.join(kinds)}; tiles "
                f"{', '.join(tiles[:6])}) from t={t[idx[0]]:.1f} s"
            )
        warnings.extend(f"DEM: {m}" for m in dem.issues[seen:])
        pd = pdop[track_ok] if pdop is not None else np.full(la.shape, np.nan)
        sd = np.full(n, np.inf)
        sd[track_ok] = dem_sigma(dem, la, lo, pd, cfg)
        zs[SRC_DEM], sig[SRC_DEM] = z, sd
        meas["dem"] = z
    elif dem is not None:
        warnings.append("DEM given but the ride has no usable lat_deg/lon_deg: DEM unused")

    # GNSS altitude, gated by pDOP and by the track gate
    g = _col(columns, "gnss_alt_m")
    if g is not None:
        sd = S.gnss_sigma(pdop, n, cfg.gnss_base_m, cfg.gnss_max_pdop)
        if pdop is None:
            warnings.append("pdop missing: GNSS altitude weighted as acceptable (pDOP 5)")
        if lat is not None:
            sd = np.where(track_ok, sd, np.inf)
        new_g = _fresh(g, lat, lon) if lat is not None and lon is not None else _fresh(g)
        poor = new_g & ~np.isfinite(sd)
        if poor.any():
            k = int(np.flatnonzero(poor)[0])
            warnings.append(
                f"GNSS: {int(poor.sum())} altitudes refused (pDOP > {cfg.gnss_max_pdop:g} or "
                f"off-track fix), first at t={t[k]:.1f} s"
            )
        g = np.where(new_g, g, np.nan)
        zs[SRC_GNSS], sig[SRC_GNSS] = g, sd
        meas["gnss_all"] = g  # every new fix's altitude, refused ones included (plots)
        meas["gnss"] = np.where(np.isfinite(sd), g, np.nan)

    # outside profile: a column, or a GPX matched to the accepted fixes
    e = _col(columns, "elevation_m")
    if e is not None:
        # a profile says something per metre of road, not per row: a new value, or the same value
        # again once the car has moved on (a flat stretch keeps holding the altitude down)
        e = np.where(_fresh(e) | _every(dist, cfg.profile_every_m), e, np.nan)
    if profile is not None:
        if track_ok.any():
            m = S.match_profile(np.where(track_ok, lat, np.nan), lon, dist, *profile)
            if not np.isfinite(m).any():
                warnings.append("outside profile: no point within reach of the GNSS track, unused")
            else:
                lost = int((track_ok & ~np.isfinite(m)).sum())
                if lost:
                    warnings.append(f"outside profile: {lost} fixes farther than 30 m from it, unmatched")
                e = m if e is None else np.where(np.isfinite(m), m, e)
        else:
            warnings.append("outside profile given but the ride has no usable GNSS track to match it: unused")
    if e is not None:
        zs[SRC_PROFILE], sig[SRC_PROFILE] = e, np.full(n, cfg.sigma_profile_m)
        meas["profile"] = e

    # longitudinal accelerometer: a slope sensor while moving
    acc = _col(columns, "accel_long_mps2")
    if acc is not None:
        z = accel_slope(t, _col(columns, "speed_mps"), acc, cfg)
        if np.isfinite(z).any():
            zs[SRC_ACCEL], sig[SRC_ACCEL] = z, np.full(n, cfg.sigma_accel_slope)
        else:
            warnings.append("accel_long_mps2: no sample while moving (or no speed_mps): accelerometer unused")

    relative = (SRC_BARO, SRC_ACCEL)
    absolute = any(k in zs for k in (SRC_DEM, SRC_GNSS, SRC_PROFILE))
    absolute = absolute and any(np.isfinite(zs[k]).any() & np.isfinite(sig[k]).any() for k in zs if k not in relative)
    if not absolute and any(k in zs for k in relative):
        warnings.append("no absolute source (DEM, GNSS, profile): altitude relative to the ride start")
    f = ElevationFilter(cfg, absolute=absolute)

    order = [k for k in (SRC_PROFILE, SRC_DEM, SRC_GNSS, SRC_BARO, SRC_ACCEL) if k in zs]
    # the filter steps only through rows that carry a measurement (a 50 Hz bus log has a new
    # pressure on one row in five); rows between take the last step's state moved along the slope
    active = np.zeros(n, bool)
    for k in order:
        active |= np.isfinite(zs[k]) & np.isfinite(sig[k])
    rows = np.flatnonzero(active)
    m = len(rows)
    X = np.zeros((max(m, 1), 3, 1))
    P = np.zeros((max(m, 1), 3, 3))
    Fs = np.zeros((max(m, 1), 3, 3))
    Qs = np.zeros((max(m, 1), 3, 3))
    mask = np.zeros(n, np.uint8)
    zl = {k: zs[k][rows].tolist() for k in order}
    sl = {k: sig[k][rows].tolist() for k in order}
    tl, dl = t[rows].tolist(), dist[rows].tolist()
    first = m
    for j in range(m):
        if j:
            f.predict(tl[j] - tl[j - 1], dl[j] - dl[j - 1])
        Fs[j], Qs[j] = f.last_F, f.last_Q
        for k in order:
            z = zl[k][j]
            if z == z and f.update(k, z, sl[k][j], tl[j]):
                mask[rows[j]] |= k
        if f.initialized:
            first = min(first, j)
            X[j] = f.kf.x
            P[j] = f.kf.P
    warnings.extend(f.events)
    for k, name in SOURCE_NAMES.items():
        if f.rejected_total[k]:
            warnings.append(f"{name}: {f.rejected_total[k]} measurements refused by the innovation gate")
    used = [SOURCE_NAMES[k] for k in SOURCE_NAMES if f.accepted_total[k]]
    if first == m:
        nan = np.full(n, np.nan)
        warnings.append("no elevation source usable: altitude and slope unknown")
        return ElevationResult(dist, nan, nan, nan, nan, [], warnings, nan, meas, mask)

    if smooth and m - first > 1:
        xs, ps, _, _ = f.kf.rts_smoother(X[first:m], P[first:m], Fs[first:m], Qs[first:m])
        X[first:m], P[first:m] = xs, ps
    # steps before the first measurement: carry the first estimate back (distance had not moved far)
    X[:first] = X[first]
    P[:first] = P[first]
    # every row from the step at or before it (the first step for rows before any)
    a = np.clip(np.searchsorted(rows, np.arange(n), side="right") - 1, 0, m - 1)
    sv = X[a, 1, 0]
    h = X[a, 0, 0] + sv * np.maximum(dist - dist[rows[a]], 0.0)
    h_sd = np.sqrt(np.maximum(P[a, 0, 0], 0))
    s_sd = np.sqrt(np.maximum(P[a, 1, 1], 0))
    slope = rise_over_run(sv)
    slope_sd = s_sd / (1.0 - np.minimum(sv * sv, 0.36)) ** 1.5
    return ElevationResult(dist, h, h_sd, np.asarray(slope), slope_sd, used, warnings, X[a, 2, 0], meas, mask)
