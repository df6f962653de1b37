"""Road load F = f0 + f1·v + f2·v² of a car from its real trips (issue 12, item 4), with uncertainty.

Two independent routes, compared with a coast-down reference (e.g. Argonne's dynamometer targets):

1. **The motor-torque log at steady speed.** Where a ride logs the motor torque (extra column
   `motor_torque_nm`, motor side, positive driving) the force the drive train puts on the road is
   T·i·η_gear/r (i the `drive_map` gear ratio, r the wheel radius, both from the profile). At steady
   speed, motors driving, that force minus the catalog's `inertia` and `grade` forces (their `force_n`,
   the slope that `prepare_ride` fuses) is the road load. It is fitted, per speed bin, against the
   catalog's own `road_load` basis (its `force_n` with unit coefficients): no second copy of the physics.
2. **The battery power** (`biro fit`, `biro_core.fit.fit_profile`): road_load f0, f2 fitted with the rest
   of the profile over the trips (the study, `bench/study_roadload.py`).

Uncertainty: bootstrap by trip (trips drawn with replacement; a trip's samples stay together, because its
wind, tyres and temperature are shared by all of them), beside the linear fit's own covariance.
Signs: speed ≥ 0 along travel; slope positive uphill; forces positive opposing motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from biro_core.effects import Context, Grade, Inertia, RideState, RoadLoad
from biro_core.errors import BiroInputError
from biro_core.numerics import smooth_derivative
from biro_core.ops import NUMPY
from biro_core.profile import Profile
from biro_core.ride import PreparedRide

TORQUE_COLUMN = "motor_torque_nm"  # the same extra column biro_core.coastdown reads
MAX_STEADY_ACCEL = 0.3  # m/s²: |dv/dt| below this is steady speed (inertia < 3 % of m·g)
MIN_SPEED_MPS = 5.0  # below this the creep, the crawl in traffic and the 0.1 km/h steps dominate
MIN_TORQUE_NM = 2.0  # motors driving: recuperation and friction braking are not road load
BIN_MPS = 2.0  # speed bins of the fit
MIN_BIN_S = 20.0  # a bin with less steady driving than this is left out
TORQUE_WINDOW_S = 2.0  # the torque smoothed like the speed (ride.SPEED_WINDOW_S)

_INERTIA, _GRADE, _ROAD_LOAD = Inertia(), Grade(), RoadLoad()
COEFFS = ("f0_n", "f1_n_s_per_m", "f2_n_s2_per_m2")


@dataclass
class SteadyLoad:
    """The road load measured sample by sample on one ride's steady, driven stretches."""

    trip: str
    speed: np.ndarray  # m/s
    force_n: np.ndarray  # road load, N, positive opposing motion
    weight_s: np.ndarray  # each sample's duration, s
    mass_kg: float
    ambient_c: float  # the ride's mean ambient temperature, °C (NaN when not logged)

    @property
    def seconds(self) -> float:
        return float(self.weight_s.sum())


@dataclass
class RoadLoadFit:
    """f0, f1, f2 with their bootstrap (by trip) and least-squares uncertainties."""

    coeffs: dict[str, float]  # f0_n, f1_n_s_per_m, f2_n_s2_per_m2 (those fitted)
    sigma_boot: dict[str, float]
    sigma_ls: dict[str, float]
    corr_boot: np.ndarray
    trips: list[str]
    seconds: float
    mass_kg: float  # time-weighted mean mass of the samples
    bins: list[tuple[float, float, float]] = field(default_factory=list)  # (v, median F, s)
    fixed: dict[str, float] = field(default_factory=dict)
    draws: np.ndarray | None = None  # the bootstrap's coefficient sets, one row per draw (free ones)

    def force_sigma_n(self, speed) -> np.ndarray:
        """Bootstrap σ of the whole road load at the given speeds (the coefficients' correlation included)."""
        speed = np.asarray(speed, dtype=float)
        if self.draws is None or len(self.draws) < 2:
            return np.full(speed.shape, np.nan)
        b = basis(speed)
        cols = [COEFFS.index(c) for c in self.coeffs]
        return (b[..., cols] @ self.draws.T).std(axis=-1, ddof=1)

    def force_n(self, speed) -> np.ndarray:
        return basis(np.asarray(speed, dtype=float)) @ np.array([self.value(c) for c in COEFFS])

    def value(self, name: str) -> float:
        return self.coeffs.get(name, self.fixed.get(name, 0.0))


def basis(speed: np.ndarray) -> np.ndarray:
    """Columns of the catalog's `road_load` force for unit f0, f1, f2 (flat road, still air, ρ = 1.2)."""
    speed = np.asarray(speed, dtype=float)
    st = RideState(speed=speed, accel=0.0, slope=0.0, air_density=1.2)
    cx = Context(mass_kg=0.0, alpha=0.0, air_speed=speed, road_load_factor=1.0)
    cols = []
    for name in COEFFS:
        unit = {c: float(c == name) for c in COEFFS}
        cols.append(np.broadcast_to(_ROAD_LOAD.force_n(unit, st, cx, NUMPY), speed.shape))
    return np.stack(cols, axis=-1)


def drive_geometry(profile: Profile) -> tuple[float, float]:
    """(gear ratio, wheel radius m) from the profile; an error naming what is missing."""
    if "drive_map" not in profile.effects or "gear_ratio" not in profile.effects["drive_map"]:
        raise BiroInputError(f"profile {profile.name}: states no drive_map gear_ratio (motor torque → wheel force)")
    return float(profile.effects["drive_map"]["gear_ratio"]), float(profile.vehicle["wheel_radius_m"])


def steady_load(ride: PreparedRide, profile: Profile, name: str, gear_efficiency: float = 1.0) -> SteadyLoad:
    """The road load on the ride's steady, driven samples from its motor-torque log.

    F_road = T·i·η/r − F_inertia − F_grade, the last two the catalog's forces with the profile's J, the
    ride's mass (vehicle + crew) and the prepared slope. η = 1 charges the gear's own loss to the road load
    (a coast-down does the same with its drag)."""
    tel = ride.telemetry
    if TORQUE_COLUMN not in tel.columns or not tel.has(TORQUE_COLUMN):
        raise BiroInputError(f"{name}: no {TORQUE_COLUMN} column (the motor-torque log); import it, e.g. "
                             "biro import … --preset tum-bmw-i3")
    gear, radius = drive_geometry(profile)
    inp = ride.inputs
    t, v = inp.t_s, inp.speed
    torque = np.asarray(tel.columns[TORQUE_COLUMN], dtype=float)
    ok = np.isfinite(torque)
    if ok.sum() < 10:
        raise BiroInputError(f"{name}: {TORQUE_COLUMN} has fewer than 10 values")
    torque = np.interp(t, t[ok], torque[ok])
    torque, _ = smooth_derivative(t, torque, TORQUE_WINDOW_S)
    mass = float(profile.vehicle["mass_kg"] + inp.crew_mass_kg)
    j = float(profile.effect_values("inertia")["rotating_mass_factor"])
    st = RideState(speed=v, accel=inp.accel, slope=inp.slope)
    cx = Context(mass_kg=mass, alpha=np.arctan(inp.slope), air_speed=v, road_load_factor=1.0)
    wheel = torque * gear * gear_efficiency / radius
    road = wheel - _INERTIA.force_n({"rotating_mass_factor": j}, st, cx, NUMPY) - _GRADE.force_n({}, st, cx, NUMPY)
    keep = (np.abs(inp.accel) < MAX_STEADY_ACCEL) & (v > MIN_SPEED_MPS) & (torque > MIN_TORQUE_NM)
    keep &= np.isfinite(road)
    temp = inp.ambient_temp_k
    ambient = float(np.nanmean(temp) - 273.15) if temp is not None and np.isfinite(temp).any() else math.nan
    return SteadyLoad(name, v[keep], road[keep], ride.weights[keep], mass, ambient)


def _bins(loads: list[SteadyLoad]) -> list[tuple[float, float, float]]:
    """(bin centre speed, median road load, seconds) per BIN_MPS speed bin over the pooled samples.

    Medians, because a sample with the brakes dragging or a gust is an outlier, not noise."""
    v = np.concatenate([s.speed for s in loads])
    f = np.concatenate([s.force_n for s in loads])
    w = np.concatenate([s.weight_s for s in loads])
    out = []
    if v.size == 0:
        return out
    edges = np.arange(MIN_SPEED_MPS, v.max() + BIN_MPS, BIN_MPS)
    idx = np.digitize(v, edges)
    for k in np.unique(idx):
        m = idx == k
        if w[m].sum() >= MIN_BIN_S:
            out.append((float(np.average(v[m], weights=w[m])), float(np.median(f[m])), float(w[m].sum())))
    return out


def _solve(bins: list[tuple[float, float, float]], free: list[str], fixed: dict[str, float]):
    """Weighted least squares on the bin medians (weight √seconds, capped: one bin cannot carry the fit)."""
    v = np.array([b[0] for b in bins])
    f = np.array([b[1] for b in bins])
    s = np.array([b[2] for b in bins])
    b = basis(v)
    cols = [COEFFS.index(c) for c in free]
    y = f - sum(b[:, COEFFS.index(c)] * val for c, val in fixed.items())
    w = np.sqrt(np.minimum(s, np.median(s) * 3.0))
    a = b[:, cols] * w[:, None]
    x, *_ = np.linalg.lstsq(a, y * w, rcond=None)
    res = y * w - a @ x
    dof = max(len(y) - len(free), 1)
    cov = float(res @ res) / dof * np.linalg.pinv(a.T @ a)
    return x, cov


def fit_steady(loads: list[SteadyLoad], free: tuple[str, ...] = COEFFS, fixed: dict[str, float] | None = None,
               n_boot: int = 200, seed: int = 0) -> RoadLoadFit:
    """Fit the free coefficients on the pooled steady samples; bootstrap by trip for their σ."""
    fixed = dict(fixed or {})
    free = [c for c in free if c not in fixed]
    loads = [s for s in loads if s.speed.size]
    if not loads:
        raise BiroInputError("no steady driven samples to fit a road load on")
    bins = _bins(loads)
    if len(bins) < len(free) + 1:
        raise BiroInputError(f"only {len(bins)} speed bins with ≥ {MIN_BIN_S:g} s of steady driving; "
                             f"{len(free)} coefficients need more")
    x, cov = _solve(bins, free, fixed)
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(n_boot):
        pick = [loads[i] for i in rng.integers(0, len(loads), len(loads))]
        bb = _bins(pick)
        if len(bb) >= len(free) + 1:
            draws.append(_solve(bb, free, fixed)[0])
    draws = np.array(draws) if draws else np.full((1, len(free)), np.nan)
    sd = draws.std(axis=0, ddof=1) if len(draws) > 1 else np.full(len(free), np.nan)
    corr = np.corrcoef(draws.T) if len(draws) > 2 and len(free) > 1 else np.eye(len(free))
    secs = sum(s.seconds for s in loads)
    mass = sum(s.mass_kg * s.seconds for s in loads) / secs
    return RoadLoadFit(
        coeffs=dict(zip(free, map(float, x))), sigma_boot=dict(zip(free, map(float, sd))),
        sigma_ls=dict(zip(free, map(float, np.sqrt(np.diag(cov))))), corr_boot=np.atleast_2d(corr),
        trips=[s.trip for s in loads], seconds=secs, mass_kg=mass, bins=bins, fixed=fixed, draws=draws,
    )


def at_mass(f0_n: float, mass_kg: float, target_kg: float) -> float:
    """f0 moved to another test mass: the rolling part of f0 is m·g·C_r, proportional to the mass."""
    return f0_n * target_kg / mass_kg


def relative_gap(fit: RoadLoadFit, reference: dict[str, float], speeds) -> np.ndarray:
    """(ours − reference) / reference of the whole road load at the given speeds."""
    ref = basis(np.asarray(speeds, dtype=float)) @ np.array([reference[c] for c in COEFFS])
    return fit.force_n(speeds) / ref - 1.0


@dataclass
class ColdFactor:
    """The catalog's `cold_road_load` measured by the torque log: F = F_warm(v)·(1 + k·max(0, T_ref − T))."""

    per_kelvin: float  # 1/K
    sigma: float  # bootstrap by trip
    trips: list[tuple[str, float, float]]  # (trip, kelvin below T_ref, its road load / the warm curve)


def cold_factor(loads: list[SteadyLoad], warm: RoadLoadFit, ref_temp_c: float = 20.0, n_boot: int = 200,
                seed: int = 0) -> ColdFactor:
    """Per trip the median ratio of its steady road load to the warm-weather curve against the kelvins below
    `ref_temp_c` (the trip's mean ambient): ratio = a·(1 + k·cold), k the `per_kelvin` of `cold_road_load`,
    independent of the battery and the drive train. The level a absorbs that a median of ratios is not the
    curve's median (a ≈ 1.07 on the i3's summer trips). σ: bootstrap by trip (the warm curve held)."""
    rows = []
    for s in loads:
        if s.speed.size and math.isfinite(s.ambient_c):
            ratio = float(np.median(s.force_n / warm.force_n(s.speed)))
            rows.append((s.trip, max(0.0, ref_temp_c - s.ambient_c), ratio, s.seconds))
    c = np.array([r[1] for r in rows])
    if np.ptp(c) < 3.0 if c.size else True:
        raise BiroInputError(f"the trips' cold below {ref_temp_c:g} °C spans under 3 K: the cold factor cannot be "
                             "measured")
    y = np.array([r[2] for r in rows])
    w = np.array([r[3] for r in rows])

    def slope(idx: np.ndarray) -> float:
        if np.ptp(c[idx]) < 1.0:
            return math.nan
        b, a = np.polyfit(c[idx], y[idx], 1, w=np.sqrt(w[idx]))
        return float(b / a)

    k = slope(np.arange(len(rows)))
    rng = np.random.default_rng(seed)
    draws = [slope(rng.integers(0, len(rows), len(rows))) for _ in range(n_boot)]
    sigma = float(np.nanstd(draws, ddof=1)) if n_boot > 1 else math.nan
    return ColdFactor(k, sigma, [(r[0], r[1], r[2]) for r in rows])
