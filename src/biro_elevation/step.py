"""One filter step for the node and for `biro elevation`: predict, gate and update per sample.

State along travelled distance s (m): x = [h, σ, b]
  h  road altitude (m, the DEM's datum),
  σ  dh/ds, rise per metre travelled (sine of the road angle; positive uphill along travel),
  b  barometer offset (m): baro altitude − h, the unknown reference plus slow weather drift.
Transition over one sample (ds m, dt s): h += σ·ds; σ random walk in distance (the road bends
up and down over tens of metres); b random walk in *time* (weather does not care whether we
move). At standstill ds = 0, so h and σ stand still and every barometer wiggle goes to b: the
slope cannot blow up. Measurements: barometer h + b; DEM, GNSS altitude and the outside profile
h, each with its own noise, all innovation-gated; a longitudinal accelerometer slope measures σ.

`FusionStep` is the only place where a sample is checked and fused: the live node
(`online.OnlineElevation`) calls it per message, the offline fusion (`fusion.fuse_ride`) per row,
so both give the same numbers on the same samples; offline may smooth afterwards (RTS).
Reported `slope` is rise over run, tan α = σ/√(1−σ²), positive uphill along travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from biro_core.atmosphere import ZERO_C_K
from biro_core.geo import from_local_m
from biro_elevation import dem as D
from biro_elevation import sources as S
from biro_elevation.dem import DemSource

DEFAULT_TEMP_C = 15.0  # ISA sea-level air, when no thermometer has spoken

SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE, SRC_ACCEL = 1, 2, 4, 8, 16
SOURCE_NAMES = {
    SRC_BARO: "barometer",
    SRC_DEM: "dem",
    SRC_GNSS: "gnss",
    SRC_PROFILE: "profile",
    SRC_ACCEL: "accelerometer",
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


def rise_over_run(sine: np.ndarray | float) -> np.ndarray | float:
    """tan α from sin α (state σ = dh/ds along the road)."""
    s = np.clip(sine, -0.6, 0.6)
    return s / np.sqrt(1.0 - s * s)


class ElevationFilter:
    """The Kalman filter itself: `predict(dt, ds)` then `update(source, z, sigma)` per measurement.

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


def dem_sigma(dem: DemSource, lat: np.ndarray, lon: np.ndarray, pdop: np.ndarray, cfg: FusionConfig) -> np.ndarray:
    """1σ (m) of the DEM height at GNSS positions: post error ⊕ terrain gradient × position error.

    On a hillside a few metres of horizontal GNSS error move the DEM sample up or down the slope;
    on the flat they do not matter. Position error = `dem_pos_sigma_per_pdop_m`·pDOP (pDOP 5 when
    unknown).
    """
    step = cfg.dem_gradient_step_m
    lat = np.atleast_1d(np.asarray(lat, float))
    lon = np.atleast_1d(np.asarray(lon, float))
    lat_n, lon_e = from_local_m(step, step, lat, lon)  # per point, so one fix or a whole ride alike
    dlat, dlon = lat_n - lat, lon_e - lon
    gy = (dem.lookup(lat + dlat, lon) - dem.lookup(lat - dlat, lon)) / (2 * step)
    gx = (dem.lookup(lat, lon + dlon) - dem.lookup(lat, lon - dlon)) / (2 * step)
    grad = np.hypot(np.nan_to_num(gx), np.nan_to_num(gy))
    pd = np.atleast_1d(np.asarray(pdop, float))
    pd = np.where(np.isfinite(pd), pd, 5.0)
    s_pos = cfg.dem_pos_sigma_per_pdop_m * np.maximum(pd, 1.0)
    return np.sqrt(cfg.sigma_dem_m**2 + (s_pos * grad) ** 2)


class DemSampler:
    """The DEM at a fix: height (m), reason code (dem.OK if known) and 1σ (`dem_sigma`).

    Pure functions of the fix, so the offline fusion `prefetch`es all its fixes in one vectorized
    lookup (fuse_ride on the virtual drive: 3.2 s one by one, 1.0 s prefetched); the node looks up
    each fix as it comes. Both go through the same `lookup_detailed` and `dem_sigma`: element by
    element the same numbers.
    """

    def __init__(self, dem: DemSource, cfg: FusionConfig):
        self.dem, self.cfg = dem, cfg
        self.cache: dict[tuple[float, float, float], tuple[float, int, float]] = {}

    @staticmethod
    def _key(lat: float, lon: float, pdop: float) -> tuple[float, float, float]:
        return lat, lon, pdop if pdop == pdop else -1.0  # NaN is no dict key

    def prefetch(self, lat: np.ndarray, lon: np.ndarray, pdop: np.ndarray) -> None:
        h, reason = self.dem.lookup_detailed(lat, lon)
        sd = np.full(len(h), np.nan)
        ok = reason == D.OK
        if ok.any():
            sd[ok] = dem_sigma(self.dem, lat[ok], lon[ok], pdop[ok], self.cfg)
        keys = [self._key(*k) for k in zip(lat.tolist(), lon.tolist(), pdop.tolist(), strict=True)]
        self.cache.update(zip(keys, zip(h.tolist(), reason.tolist(), sd.tolist(), strict=True), strict=True))

    def at(self, lat: float, lon: float, pdop: float) -> tuple[float, int, float]:
        hit = self.cache.pop(self._key(lat, lon, pdop), None)
        if hit is not None:
            return hit
        h, reason = self.dem.lookup_detailed(lat, lon)
        if reason[0] != D.OK:
            return math.nan, int(reason[0]), math.nan
        sd = float(dem_sigma(self.dem, np.array([lat]), np.array([lon]), np.array([pdop]), self.cfg)[0])
        return float(h[0]), D.OK, sd


@dataclass
class FixTally:
    """What became of the GNSS fixes: for the node's /diagnostics and the offline warnings."""

    dem_missing: int = 0
    dem_first_t: float = math.nan
    dem_kinds: set[str] = field(default_factory=set)
    dem_tiles: set[str] = field(default_factory=set)
    dem_missing_tile: str | None = None  # where the last fix found no height (None: the last one did)
    gnss_refused: int = 0  # altitude refused: pDOP too high, or the fix jumped off the track
    gnss_first_t: float = math.nan
    profile_matched: int = 0
    profile_unmatched: int = 0


class FusionStep:
    """Per sample: advance the filter to the sample's time and distance, check it, fuse it.

    Every method takes bus time `t` (s) and travelled distance `d` (m, from the wheels) of the
    sample. Samples older than the filter by more than 0.5 s are dropped (`late`). `changes` counts
    predicts and accepted updates, so an offline caller knows which rows moved the state.
    """

    def __init__(
        self,
        cfg: FusionConfig | None = None,
        absolute: bool = True,
        dem: DemSource | None = None,
        profile: S.ProfileTracker | None = None,
    ):
        self.cfg = cfg or FusionConfig()
        self.f = ElevationFilter(self.cfg, absolute=absolute)
        self.dem = dem
        self.dem_sampler = DemSampler(dem, self.cfg) if dem is not None else None
        self.profile = profile
        self.baro = S.BaroGate(self.cfg.frozen_baro_s)
        self.track = S.TrackGate(self.cfg.track_margin_m)
        self.fixes = FixTally()
        self.t: float | None = None  # time and distance the filter stands at
        self.d = 0.0
        self.temp_c: float | None = None
        self.late = 0
        self.changes = 0  # predicts and accepted updates so far
        self.predicts = 0  # the last one's transition is f.last_F, f.last_Q
        self.last_used = {k: -math.inf for k in SOURCE_NAMES}
        self.offered: dict[int, float] = {}  # source -> last measurement that passed its source checks
        self.accepted = 0  # bitmask of the sources accepted since the caller last cleared it

    def advance(self, t: float, d: float) -> bool:
        """Predict to (t, d); False (sample dropped) if t lies more than 0.5 s behind the filter."""
        if self.t is None:
            self.t, self.d = t, d
            return True
        if t < self.t - 0.5:
            self.late += 1
            return False
        dt = max(t - self.t, 0.0)
        ds = max(d - self.d, 0.0)
        if dt > 0.0 or ds > 0.0:  # a zero step is the identity: skip it
            self.f.predict(min(dt, 3600.0), ds)
            self.predicts += 1
            self.changes += 1
        self.t = max(self.t, t)
        self.d = max(self.d, d)
        return True

    def _fuse(self, src: int, t: float, d: float, z: float, sigma: float) -> bool:
        self.offered[src] = z
        if not self.advance(t, d):
            return False
        if self.f.update(src, z, sigma, t):
            self.last_used[src] = t
            self.accepted |= src
            self.changes += 1
            return True
        return False

    def temperature(self, temp_c: float) -> bool:
        """Ambient air (°C) for the barometric layers that follow; out-of-range readings ignored."""
        if math.isfinite(temp_c) and S.TEMP_RANGE_C[0] <= temp_c <= S.TEMP_RANGE_C[1]:
            self.temp_c = temp_c
            return True
        return False

    def pressure(self, t: float, d: float, p: float) -> bool:
        """A barometer sample (Pa): range, repeat/frozen and spike checks, then fused; True if fused."""
        temp_c = self.temp_c if self.temp_c is not None else DEFAULT_TEMP_C
        z = self.baro.push(t, p, temp_c + ZERO_C_K)
        return z is not None and self._fuse(SRC_BARO, t, d, z, self.cfg.sigma_baro_m)

    def fix(self, t: float, d: float, lat: float, lon: float, alt: float, pdop: float) -> None:
        """A GNSS fix: the track gate, then the outside profile and the DEM at its position, then its altitude.

        A fix without a position (NaN lat/lon) gives its altitude only (gated by pDOP alone).
        """
        c = self.cfg
        if math.isfinite(lat) or math.isfinite(lon):
            if not self.track.push(t, lat, lon, d):
                if math.isfinite(alt):
                    self._gnss_refused(t)
                return
            if self.profile is not None:
                self._profile_at(t, d, lat, lon)
            if self.dem is not None:
                self._dem_at(t, d, lat, lon, pdop)
        sd = float(S.gnss_sigma(np.array([pdop]), 1, c.gnss_base_m, c.gnss_max_pdop)[0])
        if not math.isfinite(alt):
            return
        if not math.isfinite(sd):
            self._gnss_refused(t)
            return
        self._fuse(SRC_GNSS, t, d, alt, sd)

    def _gnss_refused(self, t: float) -> None:
        tally = self.fixes
        tally.gnss_refused += 1
        if tally.gnss_refused == 1:
            tally.gnss_first_t = t

    def _profile_at(self, t: float, d: float, lat: float, lon: float) -> None:
        z = self.profile.match(lat, lon, d)
        if math.isfinite(z):
            self.fixes.profile_matched += 1
            self.profile_value(t, d, z)
        else:
            self.fixes.profile_unmatched += 1

    def _dem_at(self, t: float, d: float, lat: float, lon: float, pdop: float) -> None:
        h, reason, sd = self.dem_sampler.at(lat, lon, pdop)
        tally = self.fixes
        if reason != D.OK:
            tally.dem_missing += 1
            if tally.dem_missing == 1:
                tally.dem_first_t = t
            kind = D.REASONS[reason]
            tile = D.tile_name(lat, lon)
            tally.dem_kinds.add(kind)
            tally.dem_tiles.add(tile)
            tally.dem_missing_tile = f"{tile} ({kind})"
            return
        tally.dem_missing_tile = None
        self._fuse(SRC_DEM, t, d, h, sd)

    def profile_value(self, t: float, d: float, z: float) -> bool:
        """An outside profile's altitude (m) here."""
        return math.isfinite(z) and self._fuse(SRC_PROFILE, t, d, z, self.cfg.sigma_profile_m)

    def accel(self, t: float, d: float, sine: float) -> bool:
        """An accelerometer slope sample, sin α (positive uphill along travel)."""
        return math.isfinite(sine) and self._fuse(SRC_ACCEL, t, d, sine, self.cfg.sigma_accel_slope)

    def events(self) -> list[str]:
        """What the filter re-anchored, and how many measurements its innovation gate refused."""
        out = list(self.f.events)
        for k, name in SOURCE_NAMES.items():
            if self.f.rejected_total[k]:
                out.append(f"{name}: {self.f.rejected_total[k]} measurements refused by the innovation gate")
        return out

    @property
    def used(self) -> list[str]:
        """Names of the sources the filter accepted at least once."""
        return [SOURCE_NAMES[k] for k in SOURCE_NAMES if self.f.accepted_total[k]]
