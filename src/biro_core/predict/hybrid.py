"""The hybrid prediction before the ride: learned speed profile + learned unseen loads → physics → energy.

1. The speed model (`speed.SpeedModel`) gives each route segment a mean speed; `plan_drive` turns
   them into a drive (speed and acceleration on 1 s steps, a stop at each stop line).
2. The physics (`Model.evaluate`, the profile with what `biro fit` learned) turns the drive into
   battery power without auxiliaries; `loads.LoadModel` adds the unseen power (heating, 12 V, what
   the model misses) for the time the drive takes.
3. Calibration by k-fold over the history's rides (each ride predicted by models trained on the
   others): `drive_factor` (the driven energy over the planned drive's: a planned drive is smoother
   than a real one), then the log-ratio of measured to predicted trip energy: its mean (`bias`) and
   spread (`sigma`) give the interval, a log-normal with n − 1 degrees of freedom widened by √(1+1/n).

Without history: physics on an assumed speed (speed.fallback_speeds), no learned loads, and a
stated, uncalibrated ±PHYSICS_ONLY_SIGMA interval; `notes` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from biro_core.atmosphere import ZERO_C_K, air_density, pressure_at_altitude
from biro_core.model import Model, RideInputs
from biro_core.numerics import cumulative_trapezoid, smooth_derivative
from biro_core.predict import loads as loads_mod
from biro_core.predict.speed import Segments, SpeedModel, fallback_speeds, route_slope, segment_speeds, segments
from biro_core.ride import PreparedRide, prepare_ride
from biro_core.routefile import RouteFile, route_from_ride
from biro_core.telemetry import Telemetry

Z90 = 1.6448536269514722  # the 95 % quantile of the standard normal: p05 / p95
PHYSICS_ONLY_SIGMA = 0.15  # stated relative spread without history (±25 % at p05/p95), not calibrated
DEFAULT_SIGMA_SPEED = 0.2
DEFAULT_SIGMA_AUX_W = 300.0
STOP_DWELL_S = 10.0  # mean wait at a stop line (a share of the lights are green)
BRAKE_MPS2 = 1.2  # planned deceleration into and acceleration out of a stop
DT_S = 1.0
SPEED_FACTORS = np.array([0.6, 0.8, 1.0, 1.25, 1.5])  # the driver's speed over the planned one, evaluated once
ROAD_LOAD_FORCES = ("rolling", "aero", "road_load")
RESIDUAL_WINDOW_S = 15.0
REST_FRACTIONS = np.linspace(0.0, 0.95, 20)  # where the spread of the rest of the ride is calibrated
MIN_SIGMA = 0.01  # no model knows a trip's energy better than 1 %
PHASE_C = 1.5  # beyond this many held-out spreads, the energy used so far counts in full (see used_deviation)
AUX_TAU_S = 1800.0  # an extra load found online fades with this time constant (cabin warmed up), in the forecast too


@dataclass
class Drive:
    """A planned (or driven) drive on one time base: t, speed, accel, distance, slope (SI)."""

    t_s: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    distance: np.ndarray
    slope: np.ndarray


def plan_drive(route: RouteFile, seg_speed: np.ndarray, factor: float = 1.0, top_speed_mps: float = 60.0,
               seg: Segments | None = None) -> Drive:
    """A drive along the route at the segments' mean speeds (× factor), stopping at each stop line."""
    seg = segments(route) if seg is None else seg
    step = 5.0
    d = np.linspace(0.0, route.length_m, max(3, int(route.length_m / step) + 1))
    v = np.interp(d, seg.centers, np.clip(seg_speed * factor, 0.5, top_speed_mps))
    stops = route.column("stop")
    stop_at = route.distance_m[np.nan_to_num(stops) > 0.5] if stops is not None else np.zeros(0)
    ends = np.array([0.0, route.length_m])
    for ds in np.concatenate([stop_at, ends]):
        v = np.minimum(v, np.sqrt(2.0 * BRAKE_MPS2 * np.abs(d - ds)) + 0.3)
    dt = 2.0 * np.diff(d) / (v[1:] + v[:-1])
    t_d = np.concatenate([[0.0], np.cumsum(dt)])
    # the waits: the clock runs on at the stop line's distance
    for ds in stop_at:
        if 0.0 < ds < route.length_m:
            t_d[d > ds] += STOP_DWELL_S
    t = np.arange(0.0, t_d[-1] + DT_S, DT_S)
    dist = np.interp(t, t_d, d)
    speed = np.gradient(dist, t)
    speed, accel = smooth_derivative(t, speed, 4.0)
    speed = np.maximum(speed, 0.0)
    return Drive(t_s=t, speed=speed, accel=accel, distance=dist, slope=route_slope(route, dist))


def drive_inputs(drive: Drive, route: RouteFile, crew_mass_kg: float) -> RideInputs:
    """Model inputs of a planned drive: the route's start temperature and SOC, air density at its elevation."""
    temp_c = route.ambient_temp_c
    temp_k = None if temp_c is None else np.full(drive.t_s.size, temp_c + ZERO_C_K)
    z = route.elevation()
    rho = None
    if temp_k is not None:
        h = np.zeros(drive.t_s.size) if z is None else np.interp(drive.distance, route.distance_m, z)
        rho = air_density(pressure_at_altitude(np.clip(h, -500.0, 9000.0), temp_k), temp_k)
    soc = route.soc_pct
    return RideInputs(t_s=drive.t_s, speed=drive.speed, accel=drive.accel, slope=drive.slope,
                      crew_mass_kg=crew_mass_kg, ambient_temp_k=temp_k, air_density=rho,
                      soc0=None if soc is None else soc / 100.0)


def physics_power(model: Model, inputs: RideInputs) -> tuple[np.ndarray, np.ndarray]:
    """(battery power without logged auxiliaries, road-load power F_road·v), W, positive drawn/opposing."""
    bare = RideInputs(**{**inputs.__dict__, "aux_known_w": None})
    ev = model.evaluate(bare)
    f_road = sum((np.asarray(ev.point.forces[n], dtype=float) for n in ROAD_LOAD_FORCES if n in ev.point.forces),
                 np.zeros(len(inputs)))
    return ev.battery_power, f_road * inputs.speed


@dataclass
class HistoryRide:
    """One past ride as the learning needs it (prepared once; the study reuses it across folds)."""

    name: str
    route: RouteFile
    seg_x: np.ndarray
    seg_speed: np.ndarray
    measured_j: float
    duration_s: float
    model_drive_j: float  # physics (no aux) on the driven ride
    temp_c: float | None
    load_t: np.ndarray  # window mid-times (s since start)
    load_w: np.ndarray  # unseen power per window
    residual_var_w2: float  # variance of RESIDUAL_WINDOW_S means of the unseen power about the ride's mean
    used_at: np.ndarray  # measured energy (J) used by each of REST_FRACTIONS of the distance


def history_ride(tel: Telemetry, model: Model, prepared: PreparedRide | None = None) -> HistoryRide:
    ride = prepared if prepared is not None else prepare_ride(tel, model.profile)
    route = route_from_ride(ride.telemetry)
    seg = segments(route)
    t = ride.inputs.t_s
    speeds = segment_speeds(seg.edges, t - t[0], ride.distance - ride.distance[0])
    power, _rl = physics_power(model, ride.inputs)
    unseen = ride.measured_power - power
    lt, lw = loads_mod.windows(t - t[0], unseen)
    # the filter's measurement noise: the spread of 15 s means about the ride's mean, so the unseen power's
    # slow wander (minutes) counts as noise, not as a load to extrapolate over the rest of the ride
    _rt, rw = loads_mod.windows(t - t[0], unseen, RESIDUAL_WINDOW_S)
    return HistoryRide(
        name=tel.source, route=route, seg_x=seg.features, seg_speed=speeds, measured_j=ride.measured_energy_j,
        duration_s=ride.duration_s, model_drive_j=float(np.sum(ride.weights * power)), temp_c=route.ambient_temp_c,
        load_t=lt, load_w=lw, residual_var_w2=float(np.var(rw)) if rw.size > 2 else 0.0,
        used_at=np.interp(REST_FRACTIONS * ride.distance[-1], ride.distance,
                          cumulative_trapezoid(ride.measured_power, ride.inputs.t_s)),
    )


@dataclass
class Estimate:
    """One prediction of the whole ride's battery energy (J) with its 5 % / 95 % quantiles."""

    energy_j: float
    p05_j: float
    p95_j: float
    range_km: float | None
    fraction: float = 0.0
    t_s: float = 0.0

    def to_json(self) -> dict:
        out = {"energy_wh": round(self.energy_j / 3600.0, 1), "p05_wh": round(self.p05_j / 3600.0, 1),
               "p95_wh": round(self.p95_j / 3600.0, 1),
               "range_km": None if self.range_km is None else round(self.range_km, 1)}
        return out


@dataclass
class Plan:
    """The before-the-ride prediction and what the online filter needs to re-predict the rest.

    Per speed factor s (SPEED_FACTORS) and along the planned drive's distance: cumulative time,
    drive energy (physics, no aux) and road-load energy, so that the rest of the ride at any
    driver's speed is an interpolation, not a new physics evaluation."""

    route: RouteFile
    seg_speed: np.ndarray
    drive: Drive
    distance: np.ndarray  # the grid of the cumulative arrays
    cum_t: np.ndarray  # (len(SPEED_FACTORS), n)
    cum_drive_j: np.ndarray
    cum_road_j: np.ndarray
    before: Estimate
    usable_j: float | None
    notes: list[str] = field(default_factory=list)
    hybrid_j: float = 0.0  # the physics hybrid's whole-ride energy before the stack (before.energy_j / it: `stack`)

    @property
    def stack(self) -> float:
        """The stack's ratio (before-ride estimate over the physics hybrid's): the rest of the route is
        predicted as the whole was, so its plan is scaled by this."""
        return self.before.energy_j / self.hybrid_j if self.hybrid_j > 0 else 1.0


class Predictor:
    """Learns from the history (fit), then predicts routes (plan) and is refined online (biro_core.predict.online)."""

    def __init__(self, model: Model, family: str = "knn", folds: int = 5) -> None:
        self.model = model
        self.family = family
        self.folds = folds
        self.speed: SpeedModel | None = None
        self.loads = loads_mod.LoadModel()
        self.drive_factor = 1.0
        self.bias = 0.0
        self.sigma = PHYSICS_ONLY_SIGMA
        self.sigma_speed = DEFAULT_SIGMA_SPEED
        self.sigma_aux_w = DEFAULT_SIGMA_AUX_W
        self.residual_var_w2 = 1000.0**2
        self.sigma_rest: np.ndarray | None = None
        self.phase_sigma: np.ndarray | None = None  # spread of (used so far − planned so far) / whole, held out
        self.n_history = 0
        self.alpha = 1.0  # weight of the physics hybrid against the per-km baseline (fit)
        self.bias_base = 0.0
        self.per_km: tuple[float, float, float] | None = None
        self.notes: list[str] = []
        self.calibration: list[tuple[str, float, float]] = []  # per held-out ride: log(measured/predicted), drive ratio

    # learning -------------------------------------------------------------------------------------
    def _train(self, rides: list[HistoryRide]) -> tuple[SpeedModel, loads_mod.LoadModel]:
        x = np.vstack([r.seg_x for r in rides])
        y = np.concatenate([r.seg_speed for r in rides])
        sm = SpeedModel(self.family).fit(x, y)
        lm = loads_mod.LoadModel().fit([r.temp_c for r in rides], [r.load_t for r in rides], [r.load_w for r in rides])
        return sm, lm

    def fit(self, rides: list[HistoryRide]) -> Predictor:
        self.n_history = len(rides)
        if not rides:
            self.speed = None
            self.notes = ["no history: physics-only prediction (an assumed speed, no learned loads); "
                          f"the interval is a stated ±{Z90 * PHYSICS_ONLY_SIGMA * 100:.0f} %, not calibrated"]
            return self
        self.speed, self.loads = self._train(rides)
        self.residual_var_w2 = float(np.median([r.residual_var_w2 for r in rides])) or self.residual_var_w2
        if len(rides) < 3:
            self.notes = [f"only {len(rides)} history ride(s): no held-out calibration, stated ±"
                          f"{Z90 * PHYSICS_ONLY_SIGMA * 100:.0f} % interval"]
            return self
        k = min(self.folds, len(rides))
        ratios, speed_err, aux_err, logs = [], [], [], []
        preds = []
        for f in range(k):
            test = [r for i, r in enumerate(rides) if i % k == f]
            train = [r for i, r in enumerate(rides) if i % k != f]
            sm, lm = self._train(train)
            per_km = per_km_model(train)
            for r in test:
                v = sm.predict(r.seg_x)
                drive = plan_drive(r.route, v, top_speed_mps=self._top())
                p, _rl = physics_power(self.model, drive_inputs(drive, r.route, r.route.crew_mass_kg))
                e_drive = float(np.sum(np.gradient(drive.t_s) * p))
                e_load = lm.energy_j(r.temp_c, 0.0, float(drive.t_s[-1]))
                preds.append((r, e_drive, e_load, per_km_energy(per_km, r.route),
                              self._planned_used(drive, p, lm, r)))
                if e_drive > 0:
                    ratios.append(r.model_drive_j / e_drive)
                speed_err.append(math.log(max(r.duration_s, 1.0) / max(float(drive.t_s[-1]), 1.0)))
                if r.load_t.size:
                    aux_err.append(float(np.mean(r.load_w - lm.power_w(r.temp_c, r.load_t))))
        self.drive_factor = float(np.median(ratios)) if ratios else 1.0
        self.calibration = []
        kept = []
        logs_b = []
        for r, e_drive, e_load, e_base, used in preds:
            e = self.drive_factor * e_drive + e_load
            if e > 0 and r.measured_j > 0 and e_base > 0:
                logs.append(math.log(r.measured_j / e))
                logs_b.append(math.log(r.measured_j / e_base))
                kept.append((r, e, e_base, used))
                self.calibration.append((r.name, logs[-1], r.model_drive_j / e_drive if e_drive > 0 else math.nan))
        n = len(logs)
        self.bias = float(np.mean(logs)) if n else 0.0
        self.bias_base = float(np.mean(logs_b)) if n else 0.0
        # the stack: on the log scale, alpha × the hybrid + (1 − alpha) × the per-km baseline, alpha the
        # held-out least-squares weight (the physics earns its weight where it predicts better)
        u = -(np.array(logs) - self.bias)
        v = -(np.array(logs_b) - self.bias_base)
        dv = v - u
        self.alpha = float(np.clip(np.sum(v * dv) / max(float(np.sum(dv**2)), 1e-12), 0.0, 1.0)) if n > 2 else 1.0
        resid = self.alpha * u + (1.0 - self.alpha) * v
        self.per_km = per_km_model(rides)
        widen = math.sqrt(1.0 + 1.0 / n) * (t_quantile(n - 1) / Z90) if n > 2 else 1.0
        self.sigma = max(MIN_SIGMA, float(np.sqrt(np.sum(resid**2) / (n - 1))) * widen) if n > 2 else PHYSICS_ONLY_SIGMA
        if n > 2:
            # While driving: the energy used so far + the rest of the route as the whole was predicted (the plan's
            # rest, scaled by the stack's ratio `whole / hybrid`), against the before-ride prediction. Measured,
            # leave-one-trip-out on the i3 (bench/study_predict.py): the ride so far carries little of the rest
            # (the correlation of the rest's and the part driven's measured/planned ratios is 0.2-0.3 at 10-50 %
            # and −0.4 at 75 %), so counting what was used in full and the plan for the rest (weight 1) beat
            # blending it with the before-ride prediction by the share driven (see docs/predict.md).
            err_rest, err_phase = [], []  # held out, per fraction, in units of the whole ride's prediction
            for r, e, e_base, (drive_at, load_at) in kept:
                hybrid = e * math.exp(self.bias)
                whole = self.stacked(hybrid, e_base)
                planned = (self.drive_factor * drive_at + load_at) * math.exp(self.bias) * (whole / hybrid)
                err_rest.append(((r.measured_j - r.used_at) - (whole - planned)) / whole)  # used + plan's rest
                err_phase.append(err_rest[-1] - (r.measured_j - whole) / whole)  # (used − planned so far) / whole
            rms = np.sqrt(np.sum(np.array(err_rest) ** 2, axis=0) / (n - 1)) * widen
            # a few rides make the spread at each fraction noisy: the envelope from the end (more left to drive
            # is never easier), never above the before-ride spread
            envelope = np.maximum.accumulate(rms[::-1])[::-1]
            self.sigma_rest = np.clip(envelope, MIN_SIGMA * (1.0 - REST_FRACTIONS), self.sigma)
            self.phase_sigma = np.maximum(np.sqrt(np.sum(np.array(err_phase) ** 2, axis=0) / (n - 1)), MIN_SIGMA)
        self.sigma_speed = float(np.std(speed_err)) if len(speed_err) > 2 else DEFAULT_SIGMA_SPEED
        self.sigma_aux_w = float(np.std(aux_err)) if len(aux_err) > 2 else DEFAULT_SIGMA_AUX_W
        self.notes = [f"learned from {len(rides)} ride(s), {self.family} speed model; calibrated by {k}-fold by ride: "
                      f"drive factor {self.drive_factor:.3f}, bias {self.bias * 100:+.1f} %, weight of the physics "
                      f"against the per-km baseline {self.alpha:.2f}, spread {self.sigma * 100:.1f} %"]
        return self

    def _planned_used(self, drive: Drive, power: np.ndarray, lm: loads_mod.LoadModel,
                      r: HistoryRide) -> tuple[np.ndarray, np.ndarray]:
        """Planned drive energy and load energy used by each of REST_FRACTIONS of the distance."""
        d_at = REST_FRACTIONS * drive.distance[-1]
        cum = cumulative_trapezoid(power, drive.t_s)
        du, first = np.unique(drive.distance, return_index=True)
        t_at = np.interp(d_at, du, drive.t_s[first])
        load_at = np.array([lm.energy_j(r.temp_c, 0.0, float(t)) for t in t_at])
        return np.interp(d_at, du, cum[first]), load_at

    def rest_sigma(self, fraction: float) -> float:
        """Held-out spread of the plan's energy for the rest of the ride from `fraction` on, as a share of the
        whole ride's predicted energy (the before-ride spread scaled by the share left, without calibration)."""
        if self.sigma_rest is None:
            return self.sigma * max(0.0, 1.0 - fraction)
        return float(np.interp(fraction, np.append(REST_FRACTIONS, 1.0), np.append(self.sigma_rest, 0.0)))


    def used_deviation(self, fraction: float, deviation_j: float, whole_j: float) -> tuple[float, float]:
        """How much of 'used so far − planned so far' (J) counts in the online estimate, and its variance (J²).

        It counts in full (e4b97a5: the energy used so far is used as measured). Within PHASE_C held-out spreads
        it is mostly the plan's phase (a stop just behind or ahead) and adds no variance; the part beyond (a
        heater, a jam: what the history never showed) adds its own uncertainty."""
        if self.phase_sigma is None:
            return deviation_j, 0.0
        xs = np.append(REST_FRACTIONS, 1.0)
        band = PHASE_C * float(np.interp(fraction, xs, np.append(self.phase_sigma, self.phase_sigma[-1])))
        band *= whole_j
        beyond = deviation_j - float(np.clip(deviation_j, -band, band))
        return deviation_j, (0.5 * beyond) ** 2

    def stacked(self, hybrid_j: float, base_j: float) -> float:
        """The before-the-ride estimate: the hybrid (bias applied) stacked with the per-km baseline."""
        if self.alpha >= 1.0 or base_j <= 0:
            return hybrid_j
        return math.exp(self.alpha * math.log(hybrid_j) + (1.0 - self.alpha) * (math.log(base_j) + self.bias_base))

    def _top(self) -> float:
        return float(self.model.profile.vehicle.get("top_speed_mps", 60.0))

    # prediction -----------------------------------------------------------------------------------
    def segment_speeds(self, route: RouteFile, seg: Segments | None = None) -> np.ndarray:
        seg = segments(route) if seg is None else seg
        if self.speed is None:
            return fallback_speeds(seg, self._top())
        return self.speed.predict(seg.features)

    def plan(self, route: RouteFile, soc_pct: float | None = None) -> Plan:
        """The prediction before the ride, and the tables the online refinement reads."""
        seg = segments(route)
        v = self.segment_speeds(route, seg)
        crew = route.crew_mass_kg
        grid = None
        cum_t, cum_d, cum_r = [], [], []
        base = None
        for s in SPEED_FACTORS:
            drive = plan_drive(route, v, float(s), self._top(), seg)
            p, rl = physics_power(self.model, drive_inputs(drive, route, crew))
            if grid is None:
                grid = np.linspace(0.0, route.length_m, max(3, int(route.length_m / 10.0) + 1))
            du, first = np.unique(drive.distance, return_index=True)
            cum_t.append(np.interp(grid, du, drive.t_s[first]))
            cum_d.append(np.interp(grid, du, cumulative_trapezoid(p, drive.t_s)[first]))
            cum_r.append(np.interp(grid, du, cumulative_trapezoid(rl, drive.t_s)[first]))
            if s == 1.0:
                base = drive
        soc = route.soc_pct if soc_pct is None else soc_pct
        notes = list(self.notes)
        if soc is None:
            notes.append("no soc_pct in the route: range_km assumes a full battery")
            soc = 100.0
        if route.ambient_temp_c is None:
            notes.append("no ambient_temp_c in the route: no cold road load, loads at their mean")
        plan = Plan(route=route, seg_speed=v, drive=base, distance=grid, cum_t=np.array(cum_t),
                    cum_drive_j=np.array(cum_d), cum_road_j=np.array(cum_r), before=None,  # type: ignore[arg-type]
                    usable_j=self.model.profile.energy_j * soc / 100.0, notes=notes)
        e = self.nominal_rest(plan, 0.0, 0.0, np.zeros(3))
        plan.hybrid_j = e
        if self.per_km is not None:
            e = self.stacked(e, per_km_energy(self.per_km, route))
        lo, hi = e * math.exp(-Z90 * self.sigma), e * math.exp(Z90 * self.sigma)
        plan.before = Estimate(e, lo, hi, range_km(plan.usable_j, e, route.length_m), 0.0, 0.0)  # e: the median
        return plan

    def rest_tables(self, plan: Plan, d_now: float, s: float) -> tuple[float, float, float]:
        """(time, drive energy, road-load energy) of the rest of the route from d_now at speed factor s."""
        s = float(np.clip(s, SPEED_FACTORS[0], SPEED_FACTORS[-1]))
        out = []
        for table in (plan.cum_t, plan.cum_drive_j, plan.cum_road_j):
            rest = table[:, -1] - np.array([np.interp(d_now, plan.distance, row) for row in table])
            out.append(float(np.interp(s, SPEED_FACTORS, rest)))
        return out[0], out[1], out[2]

    def nominal_rest(self, plan: Plan, d_now: float, t_now: float, x: np.ndarray) -> float:
        """Energy (J) of the rest of the route with the online states x = (extra aux W, road-load factor − 1,
        speed factor − 1); x = 0 is the before-the-ride prediction."""
        t_rest, e_drive, e_road = self.rest_tables(plan, d_now, 1.0 + float(x[2]))
        temp = plan.route.ambient_temp_c
        e_load = self.loads.energy_j(temp, t_now, t_now + t_rest) if self.speed is not None else 0.0
        base = (self.drive_factor * e_drive + e_load) * math.exp(self.bias)
        aux_s = AUX_TAU_S * (1.0 - math.exp(-t_rest / AUX_TAU_S))  # ∫ exp(−t/τ) dt over the rest
        return base + float(x[0]) * aux_s + float(x[1]) * self.drive_factor * e_road


def per_km_model(rides: list[HistoryRide]) -> tuple[float, float, float]:
    """The issue's best simple predictor, learned from rides: energy per metre linear in the ambient
    temperature (slope J/m/K, intercept J/m, the mean temperature for routes without one); the fleet
    average when the temperatures do not spread."""
    e = np.array([r.measured_j for r in rides])
    d = np.array([r.route.length_m for r in rides])
    temp = np.array([np.nan if r.temp_c is None else r.temp_c for r in rides])
    ok = np.isfinite(temp)
    if ok.sum() >= 3 and np.ptp(temp[ok]) > 1.0:
        slope, icpt = np.polyfit(temp[ok], (e / d)[ok], 1, w=np.sqrt(d[ok]))
        return float(slope), float(icpt), float(np.mean(temp[ok]))
    return 0.0, float(e.sum() / d.sum()), float(np.nanmean(temp)) if ok.any() else 15.0


def per_km_energy(model: tuple[float, float, float], route: RouteFile) -> float:
    slope, icpt, mean_t = model
    temp = route.ambient_temp_c
    return max((slope * (mean_t if temp is None else temp) + icpt) * route.length_m, 1.0)


def t_quantile(dof: int) -> float:
    """The 95 % quantile of Student's t: few held-out rides give a spread that is itself uncertain."""
    from scipy.stats import t

    return float(t.ppf(0.95, max(dof, 1)))


def range_km(usable_j: float | None, energy_j: float, distance_m: float, used_j: float = 0.0) -> float | None:
    """How far the energy left goes at the predicted consumption (energy_j over distance_m)."""
    if usable_j is None or energy_j <= 0 or distance_m <= 0:
        return None
    return max(0.0, usable_j - used_j) / (energy_j / distance_m) / 1000.0


def history_from_rides(tels: list[Telemetry], model: Model) -> list[HistoryRide]:
    return [history_ride(t, model) for t in tels]
