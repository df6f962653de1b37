"""Coast-down identification (paper 3.2, eq. 9–11; contract §9): C_a and C_r with honest uncertainty.

The car rolls with no traction, so its speed obeys paper eq. 9 with the catalog's own force terms
(`rolling`, `aero`, `grade`, `inertia`, `wind` of `biro_core.effects`), here per unit mass:

    J·dv/dt = −( g·(C_r·cos α + sin α) + ρ·C_a·A·x·|x| / (2m) ),   x = v + u  (air speed, u = w·c)

m = vehicle + crew (+ extra_mass), J, A and g from the profile; ρ from the run's pressure and
temperature when logged; α = atan(slope), slope positive uphill; u the steady wind's component
against travel (w > 0 a headwind on the reference heading, c = cos of the run's heading to it).
`road_force_n` evaluates these forces through the catalog effects themselves; tests check it against
`Model.mechanics`.

We fit the *speed* (eq. 11), not a differentiated acceleration: all runs jointly, parameters
θ = [C_a, C_r, v0 of each run, (w)]. Where a run's road is flat (or of one constant slope) and its
air speed offset steady, eq. 10 has a closed form, with a = g(C_r cos α + sin α) > 0 and
b = ρC_aA/(2m):  x(t) = s·tan(atan(x0/s) − k·t),  s = √(a/b),  k = √(ab)/J.  Elsewhere
(elevation varying along the run, a turning heading, a descent steeper than rolling, the air speed
changing sign) a fixed-step RK4 on the same force integrates it. The Jacobian is by forward
differences, all columns of a run evaluated at once (numpy broadcasting), and a Levenberg–Marquardt
loop of our own converges in a few steps because the speed is nearly linear in the parameters.

Uncertainty: cov = s²·(JᵀJ)⁻¹ with s² the residual variance, inflated by (1+r1)/(1−r1) when the
residuals' lag-1 autocorrelation r1 is positive (quantised or filtered speed is not white noise;
white noise is left as it is). Advice: the same information matrix plus that of simulated extra
runs (flat, one each way, at the data's sampling and noise), until 1.96·σ(C_a) ≤ the target.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from biro_core.effects import Aero, Context, G, Grade, RideState, Rolling
from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.ops import NUMPY
from biro_core.profile import Profile
from biro_core.ride import prepare_ride
from biro_core.telemetry import Telemetry

MIN_SPEED_MPS = 0.5  # below this the wheel-speed sensor and rolling resistance stop being trustworthy
FLAT_SLOPE_SPAN = 1e-3  # a run whose slope varies by less than this is one constant slope (closed form)
STEADY_HEADING_SPAN = 0.05  # rad: cos(heading − reference) varying less than this is a steady wind
MAX_STEP_S = 0.05  # RK4 sub-step
Z95_1D = 1.959964  # two-sided 95 % of one normal variable
CHI2_95_2D = 5.991465  # 95 % of a χ² with 2 degrees of freedom (the confidence ellipse)
TARGET_CA_95 = 0.02
PLAN_MARGIN = 0.975  # plan to 97.5 % of the target: the noise estimate of the new runs scatters too
MAX_PLAN_PAIRS = 50
MIN_RUN_S = 3.0
MIN_CLEAN_SHARE = 0.5  # a run whose clean stretch is shorter than this share of it is refused
OPPOSITE_COS = -0.5  # two runs are "opposite" when their headings differ by more than 120°
OUTLIER_SIGMAS = 6.0
TORQUE_COLUMN = "motor_torque_nm"  # an extra telemetry column (motor side, N·m), used where a ride logs it
TORQUE_SHARE = 0.2  # |motor force at the wheels| above this share of the rolling resistance counts as traction


@dataclass
class CoastRun:
    """One coast-down as the fit needs it (SI). `slope` per sample, positive uphill; `wind_cos` per
    sample: cos(heading − reference heading), 0 when the heading is unknown (no wind term)."""

    name: str
    t_s: np.ndarray  # from 0
    speed_mps: np.ndarray  # measured, raw (not smoothed)
    mass_kg: float
    air_density: float
    slope: np.ndarray | None = None
    heading_rad: np.ndarray | None = None
    note: str = ""  # what was trimmed and why
    wind_cos: np.ndarray | None = None  # set by the fit

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float) - float(self.t_s[0])
        self.speed_mps = np.asarray(self.speed_mps, dtype=float)


@dataclass(frozen=True)
class Vehicle:
    """The profile's numbers the coast-down needs: J, A, g and the start values of C_a, C_r."""

    rotating_mass_factor: float
    frontal_area_m2: float
    g: float
    c_a0: float
    c_r0: float
    vehicle_mass_kg: float  # vehicle + extra_mass, without crew
    default_air_density: float
    top_speed_mps: float


def vehicle_of(profile: Profile) -> Vehicle:
    """J, A, g, mass and the start values from the profile (one home for the vehicle's numbers)."""
    if "aero" not in profile.effects or "frontal_area_m2" not in profile.effects["aero"]:
        raise BiroInputError(f"profile {profile.name}: states no aero frontal_area_m2; C_a needs the frontal area "
                             "(effects: aero: {frontal_area_m2: …})")
    model = Model(profile)
    extra = sum(e.extra_mass_kg(model.values[n]) for n, e in model.effects.items())
    return Vehicle(
        rotating_mass_factor=profile.effect_values("inertia")["rotating_mass_factor"],
        frontal_area_m2=profile.effect_values("aero")["frontal_area_m2"],
        g=G,
        c_a0=profile.effect_values("aero")["c_a"],
        c_r0=profile.effect_values("rolling")["c_r"],
        vehicle_mass_kg=model.vehicle_mass + extra,
        default_air_density=profile.vehicle["air_density_kg_m3"],
        top_speed_mps=profile.vehicle["top_speed_mps"],
    )


_ROLLING, _AERO, _GRADE = Rolling(), Aero(), Grade()


def road_force_n(veh: Vehicle, c_a, c_r, mass_kg, rho, speed, slope=0.0, air_offset=0.0):
    """Paper eq. 9, N, opposing motion: the catalog's own `rolling`, `aero` and `grade` forces (their
    `force_n`, not a copy), with the air speed v + `air_offset` that the `wind` effect would give."""
    st = RideState(speed=speed, accel=0.0, slope=slope, air_density=rho)
    cx = Context(mass_kg=mass_kg, alpha=np.arctan(slope), air_speed=speed + air_offset, road_load_factor=1.0,
                 g=veh.g)
    return (_ROLLING.force_n({"c_r": c_r}, st, cx, NUMPY)
            + _AERO.force_n({"c_a": c_a, "frontal_area_m2": veh.frontal_area_m2}, st, cx, NUMPY)
            + _GRADE.force_n({}, st, cx, NUMPY))


# --- runs from rides ----------------------------------------------------------------------------


def _longest_true(mask: np.ndarray) -> tuple[int, int]:
    """[start, stop) of the longest stretch of True."""
    best, start = (0, 0), None
    for i, ok in enumerate(np.append(mask, False)):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    return best


def torque_limit_nm(profile: Profile, mass_kg: float) -> float:
    """The motor torque (N·m) that puts TORQUE_SHARE of the rolling resistance on the road: T·i/r, with the
    gear ratio i of the profile's drive_map (1 for hub motors) and its wheel radius r."""
    gear = profile.effect_values("drive_map")["gear_ratio"] if "drive_map" in profile.model else 1.0
    c_r = profile.effect_values("rolling")["c_r"]
    return TORQUE_SHARE * mass_kg * G * c_r * profile.vehicle["wheel_radius_m"] / gear


def torque_mask(tel: Telemetry, limit_nm: float) -> tuple[np.ndarray, str]:
    """Samples where the logged motor torque (extra column motor_torque_nm) exceeds the limit; none if not logged."""
    if TORQUE_COLUMN not in tel.columns or not tel.has(TORQUE_COLUMN):
        return np.zeros(len(tel), dtype=bool), ""
    torque = np.nan_to_num(np.asarray(tel.columns[TORQUE_COLUMN], dtype=float))
    bad = np.abs(torque) > limit_nm
    return bad, (f"motor torque up to {np.abs(torque[bad]).max():.1f} N·m (limit {limit_nm:.1f})" if bad.any() else "")


def traction_mask(tel: Telemetry, current_a: np.ndarray, max_current_a: float) -> tuple[np.ndarray, str]:
    """Samples where the drive works (battery current off its standstill draw, or a pedal pressed).

    The standstill draw is the run's 20th-percentile current (a coast-down draws it most of the
    time); the tolerance is 4 robust σ of the current, at least 1 % of the pack's largest discharge
    current. Returns the mask and what it saw, for the one-line reason."""
    base = float(np.percentile(current_a, 20))
    mad = float(np.median(np.abs(current_a - np.median(current_a))))
    tol = max(4 * 1.4826 * mad, 0.01 * max_current_a)
    drive = current_a > base + tol
    regen = current_a < base - tol
    bad = drive | regen
    what = []
    if drive.any():
        what.append(f"battery current up to {current_a[drive].max():.1f} A, above its standstill draw {base:.1f} A "
                    "(traction)")
    if regen.any():
        what.append(f"battery current down to {current_a[regen].min():.1f} A, below its standstill draw {base:.1f} A "
                    "(recuperation)")
    for col, label in (("accel_pedal", "accelerator"), ("brake_pedal", "brake")):
        if tel.has(col):
            pressed = np.nan_to_num(np.asarray(tel.columns[col], dtype=float)) > 0.02
            if pressed.any():
                what.append(f"{label} pedal pressed")
                bad |= pressed
    return bad, "; ".join(what)


def drive_current(tel: Telemetry) -> np.ndarray:
    """Battery current (A, positive discharging) less the logged auxiliary power's share (aux_power_w / V):
    a heater or compressor cycling during a coast-down is no traction."""
    amp = np.asarray(tel.columns["battery_current_a"], dtype=float)
    if tel.has("aux_power_w"):
        aux = np.nan_to_num(np.asarray(tel.columns["aux_power_w"], dtype=float))
        amp = amp - aux / np.maximum(np.asarray(tel.columns["battery_voltage_v"], dtype=float), 1.0)
    return amp


def run_from_ride(tel: Telemetry, profile: Profile, name: str, veh: Vehicle | None = None) -> CoastRun:
    """A coast-down run from any RIDE: slope, heading and ρ by `prepare_ride`; traction trimmed or refused."""
    veh = veh or vehicle_of(profile)
    prep = prepare_ride(tel, profile)
    tel = prep.telemetry
    t = np.asarray(tel.columns["t_s"], dtype=float)
    v = np.asarray(tel.columns["speed_mps"], dtype=float)
    bad, what = traction_mask(tel, drive_current(tel), profile.battery["max_discharge_current_a"])
    by_torque, said = torque_mask(tel, torque_limit_nm(profile, veh.vehicle_mass_kg + tel.crew_mass_kg))
    bad |= by_torque
    what = "; ".join(filter(None, (what, said)))
    i0, i1 = _longest_true(~bad & (v > MIN_SPEED_MPS))
    note = ""
    if bad.any():
        clean = t[i1 - 1] - t[i0] if i1 > i0 else 0.0
        if clean < MIN_RUN_S or clean < MIN_CLEAN_SHARE * (t[-1] - t[0]):
            raise BiroInputError(f"{name}: not a coast-down: {what}; the clean stretch is {clean:.1f} s of "
                                 f"{t[-1] - t[0]:.1f} s")
        note = f"{what}: trimmed to {t[i0] - t[0]:.1f}–{t[i1 - 1] - t[0]:.1f} s"
    sel = slice(i0, i1)
    if i1 - i0 < 10 or t[i1 - 1] - t[i0] < MIN_RUN_S:
        raise BiroInputError(f"{name}: fewer than 10 samples or {MIN_RUN_S:.0f} s above {MIN_SPEED_MPS} m/s")
    rho = prep.inputs.air_density
    rho = veh.default_air_density if rho is None else float(np.mean(np.asarray(rho)[sel]))
    slope = prep.inputs.slope[sel] if prep.slope_source != "none" else None
    heading = prep.inputs.heading[sel] if prep.inputs.heading is not None else None
    return CoastRun(name=name, t_s=t[sel], speed_mps=v[sel], mass_kg=veh.vehicle_mass_kg + tel.crew_mass_kg,
                    air_density=rho, slope=slope, heading_rad=heading, note=note)


MIN_SEGMENT_S = 5.0  # a coasting stretch shorter than this holds too little to fit
MIN_SEGMENT_DROP_MPS = 1.0  # ... and one whose speed changes less than this
EDGE_S = 0.3  # cut from both ends of a found segment: the current and the pedals lag each other


def detect_segments(tel: Telemetry, profile: Profile, name: str, veh: Vehicle | None = None) -> list[CoastRun]:
    """Coast-down segments in an ordinary ride: stretches with no traction (`--detect`).

    No traction = the battery current within the tolerance of `traction_mask` around the standstill
    draw (the median current while the car stands, below the profile's standstill speed), neither
    pedal pressed and the motor torque (extra column motor_torque_nm) within `torque_limit_nm` where
    logged, the speed above MIN_SPEED_MPS; kept when ≥ MIN_SEGMENT_S long and the speed changes by
    ≥ MIN_SEGMENT_DROP_MPS. Slope, heading and ρ as for a run (`prepare_ride`)."""
    veh = veh or vehicle_of(profile)
    prep = prepare_ride(tel, profile)
    tel = prep.telemetry
    t = np.asarray(tel.columns["t_s"], dtype=float)
    v = np.asarray(tel.columns["speed_mps"], dtype=float)
    amp = drive_current(tel)
    standing = v <= profile.vehicle["standstill_speed_mps"]
    if standing.sum() < 5:
        raise BiroInputError(f"{name}: the car never stands in the ride, so its standstill draw is unknown; "
                             "--detect needs a few seconds at standstill")
    base = float(np.median(amp[standing]))
    mad = float(np.median(np.abs(amp[standing] - base)))
    tol = max(4 * 1.4826 * mad, 0.01 * profile.battery["max_discharge_current_a"])
    coast = (np.abs(amp - base) <= tol) & (v > MIN_SPEED_MPS)
    for col in ("accel_pedal", "brake_pedal"):
        if tel.has(col):
            coast &= np.nan_to_num(np.asarray(tel.columns[col], dtype=float)) <= 0.02
    coast &= ~torque_mask(tel, torque_limit_nm(profile, veh.vehicle_mass_kg + tel.crew_mass_kg))[0]
    rho_all = prep.inputs.air_density
    found = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], coast.astype(int), [0]])))
    for i0, i1 in zip(edges[::2], edges[1::2]):
        keep = (t >= t[i0] + EDGE_S) & (t <= t[i1 - 1] - EDGE_S)
        idx = np.flatnonzero(keep)
        if idx.size < 10 or t[idx[-1]] - t[idx[0]] < MIN_SEGMENT_S or np.ptp(v[idx]) < MIN_SEGMENT_DROP_MPS:
            continue
        rho = veh.default_air_density if rho_all is None else float(np.mean(np.asarray(rho_all)[idx]))
        found.append(CoastRun(
            name=f"{name}@{t[idx[0]]:.1f}–{t[idx[-1]]:.1f} s", t_s=t[idx], speed_mps=v[idx],
            mass_kg=veh.vehicle_mass_kg + tel.crew_mass_kg, air_density=rho,
            slope=prep.inputs.slope[idx] if prep.slope_source != "none" else None,
            heading_rad=prep.inputs.heading[idx] if prep.inputs.heading is not None else None,
            note=f"found in an ordinary ride: current {base:.1f} ± {tol:.1f} A (standstill draw), no pedal"))
    return found


# --- the model of one run -----------------------------------------------------------------------


def _closed_form_ok(run: CoastRun) -> bool:
    flat = run.slope is None or np.ptp(run.slope) < FLAT_SLOPE_SPAN
    steady = run.wind_cos is None or np.ptp(run.wind_cos) < STEADY_HEADING_SPAN
    return bool(flat and steady)


def _run_model(veh: Vehicle, run: CoastRun, c_a: float, c_r: float, v0: float, w: float):
    """Modelled speed of one run (N,) and its derivatives (N, 4) by [C_a, C_r, v0, w]."""
    if _closed_form_ok(run):
        out = _closed_form(veh, run, c_a, c_r, v0, w)
        if out is not None:
            return out
    base = np.array([c_a, c_r, v0, w], dtype=float)
    steps = 1e-6 * np.maximum(np.abs(base), 1e-2)
    sets = np.tile(base, (5, 1))
    sets[1:] += np.diag(steps)
    v = _rk4(veh, run, sets[:, 0], sets[:, 1], sets[:, 2], sets[:, 3])
    return v[0], ((v[1:] - v[0]) / steps[:, None]).T


def _closed_form(veh, run, c_a, c_r, v0, w):
    """Eq. 10 solved: x = s·tan(φ0 − k·t), with its derivatives written out (chain rule through a, b)."""
    slope = 0.0 if run.slope is None else float(np.mean(run.slope))
    alpha = math.atan(slope)
    c = 0.0 if run.wind_cos is None else float(np.mean(run.wind_cos))
    u = w * c
    a = veh.g * (c_r * math.cos(alpha) + math.sin(alpha))
    db_dca = 0.5 * run.air_density * veh.frontal_area_m2 / run.mass_kg
    b = db_dca * c_a
    x0 = v0 + u
    if a <= 0 or b <= 0 or x0 <= 0:
        return None
    s = math.sqrt(a / b)
    k = math.sqrt(a * b) / veh.rotating_mass_factor
    phi0 = math.atan(x0 / s)
    t = run.t_s
    if phi0 - k * t[-1] <= 0:  # the air speed would reach zero inside the run: the integrator takes it
        return None
    tan = np.tan(phi0 - k * t)
    sec2 = 1.0 + tan * tan
    x = s * tan
    dx_ds = tan - s * sec2 * x0 / (s * s + x0 * x0)
    dx_dk = -s * sec2 * t
    dx_da = dx_ds * s / (2 * a) + dx_dk * k / (2 * a)
    dx_db = -dx_ds * s / (2 * b) + dx_dk * k / (2 * b)
    dx_dx0 = sec2 * s * s / (s * s + x0 * x0)
    jac = np.empty((t.size, 4))
    jac[:, 0] = dx_db * db_dca
    jac[:, 1] = dx_da * veh.g * math.cos(alpha)
    jac[:, 2] = dx_dx0
    jac[:, 3] = c * (dx_dx0 - 1.0)
    return x - u, jac


def _rk4(veh, run, c_a, c_r, v0, w):
    t = run.t_s
    n = t.size
    slope = np.zeros(n) if run.slope is None else run.slope
    cw = np.zeros(n) if run.wind_cos is None else run.wind_cos
    j = veh.rotating_mass_factor
    kb = 0.5 * run.air_density * veh.frontal_area_m2 * c_a / run.mass_kg

    def accel(v, s, c):
        alpha = math.atan(s)
        x = v + w * c
        return -(veh.g * (c_r * math.cos(alpha) + math.sin(alpha)) + kb * x * np.abs(x)) / j

    out = np.empty((c_a.size, n))
    v = v0.astype(float).copy()
    out[:, 0] = v
    for i in range(n - 1):
        dt = t[i + 1] - t[i]
        m = max(1, math.ceil(dt / MAX_STEP_S))
        h = dt / m
        for q in range(m):
            f0, f1 = q / m, (q + 1) / m
            fm = 0.5 * (f0 + f1)
            s0, s1 = slope[i] + f0 * (slope[i + 1] - slope[i]), slope[i] + f1 * (slope[i + 1] - slope[i])
            sm = slope[i] + fm * (slope[i + 1] - slope[i])
            c0, c1 = cw[i] + f0 * (cw[i + 1] - cw[i]), cw[i] + f1 * (cw[i + 1] - cw[i])
            cm = cw[i] + fm * (cw[i + 1] - cw[i])
            k1 = accel(v, s0, c0)
            k2 = accel(v + 0.5 * h * k1, sm, cm)
            k3 = accel(v + 0.5 * h * k2, sm, cm)
            k4 = accel(v + h * k3, s1, c1)
            v = np.maximum(v + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), 0.0)  # a stopped car stays stopped
        out[:, i + 1] = v
    return out


# --- the joint fit -------------------------------------------------------------------------------


@dataclass
class CoastFit:
    """The result of `fit_runs`. σ are one standard deviation; `cov` over [C_a, C_r, v0..., (w)]."""

    c_a: float
    c_r: float
    sigma_c_a: float
    sigma_c_r: float
    corr: float
    wind_mps: float | None
    sigma_wind_mps: float | None
    v0: list[float]
    cov: np.ndarray
    info: np.ndarray  # JᵀJ / s², same order as cov
    noise_mps: float  # residual σ after the autocorrelation inflation
    rmse_speed_mps: float
    fit_ms: float
    runs: list[CoastRun]
    fitted: list[np.ndarray]
    iterations: int
    notes: list[str] = field(default_factory=list)
    weights: list[float] = field(default_factory=list)  # each run's share of the information on C_a

    @property
    def half_width_c_a_95(self) -> float:
        return Z95_1D * self.sigma_c_a


def _wind_axis(runs: list[CoastRun]) -> bool:
    """Set each run's wind_cos against the first run with a heading; True when opposite runs exist."""
    ref = next((r.heading_rad for r in runs if r.heading_rad is not None), None)
    if ref is None:
        for r in runs:
            r.wind_cos = None
        return False
    ref_mean = math.atan2(float(np.mean(np.sin(ref))), float(np.mean(np.cos(ref))))
    means = []
    for r in runs:
        r.wind_cos = None if r.heading_rad is None else np.cos(r.heading_rad - ref_mean)
        if r.wind_cos is not None:
            means.append(float(np.mean(r.wind_cos)))
    return bool(means) and max(means) > -OPPOSITE_COS and min(means) < OPPOSITE_COS


@dataclass
class _Eval:
    """The runs evaluated at one θ: residuals, the normal equations JᵀJ and Jᵀr, per-run Jacobian blocks
    (columns C_a, C_r, own v0, (w)): the full Jacobian is mostly zeros, so it is never built."""

    res: np.ndarray
    jtj: np.ndarray
    jtr: np.ndarray
    fitted: list[np.ndarray]
    blocks: list[np.ndarray]

    @property
    def ssr(self) -> float:
        return float(self.res @ self.res)


def _evaluate(veh, runs, theta, fit_wind) -> _Eval:
    """Residuals (measured − modelled) of every run and the normal equations of the model by θ."""
    p = theta.size
    res = np.empty(sum(r.t_s.size for r in runs))
    jtj = np.zeros((p, p))
    jtr = np.zeros(p)
    fitted, blocks = [], []
    row = 0
    w = float(theta[-1]) if fit_wind else 0.0
    ncol = 4 if fit_wind else 3
    for k, run in enumerate(runs):
        v, dv = _run_model(veh, run, float(theta[0]), float(theta[1]), float(theta[2 + k]), w)
        n = run.t_s.size
        r = run.speed_mps - v
        res[row:row + n] = r
        idx = [0, 1, 2 + k] + ([p - 1] if fit_wind else [])
        blk = dv[:, :ncol]
        jtj[np.ix_(idx, idx)] += blk.T @ blk
        jtr[idx] += blk.T @ r
        fitted.append(v)
        blocks.append(blk)
        row += n
    return _Eval(res, jtj, jtr, fitted, blocks)


def _lag1(res_by_run: list[np.ndarray]) -> float:
    num = sum(float(np.dot(r[1:], r[:-1])) for r in res_by_run)
    den = sum(float(np.dot(r, r)) for r in res_by_run)
    return num / den if den > 0 else 0.0


def fit_runs(veh: Vehicle, runs: list[CoastRun], fit_wind: bool | None = None, max_iter: int = 40) -> CoastFit:
    """C_a, C_r, each run's start speed (and a steady wind when runs go both ways), jointly, with σ.

    Samples whose residual exceeds OUTLIER_SIGMAS robust σ (a CAN dropout reading 0, a spike) are left
    out and the fit repeated once; white noise reaches 6σ once in 10⁹ samples, so honest data keep all."""
    if not runs:
        raise BiroInputError("no coast-down runs to fit")
    started = time.perf_counter()
    fit = _fit_once(veh, runs, fit_wind, max_iter)
    robust = 1.4826 * float(np.median(np.abs(np.concatenate([r.speed_mps - f for r, f in zip(runs, fit.fitted)]))))
    keep = [np.abs(r.speed_mps - f) <= OUTLIER_SIGMAS * robust for r, f in zip(runs, fit.fitted)]
    dropped = sum(int((~k).sum()) for k in keep)
    if robust > 0 and dropped:
        cleaned = [_masked(r, k) for r, k in zip(runs, keep)]
        fit = _fit_once(veh, cleaned, fit_wind, max_iter)
        fit.notes.insert(0, f"{dropped} outlying speed sample(s) (beyond {OUTLIER_SIGMAS:.0f} robust σ = "
                            f"{OUTLIER_SIGMAS * robust:.3f} m/s) left out")
    fit.fit_ms = 1000.0 * (time.perf_counter() - started)
    return fit


def _masked(run: CoastRun, keep: np.ndarray) -> CoastRun:
    cut = (lambda a: None if a is None else np.asarray(a)[keep])  # noqa: E731
    return CoastRun(name=run.name, t_s=run.t_s[keep], speed_mps=run.speed_mps[keep], mass_kg=run.mass_kg,
                    air_density=run.air_density, slope=cut(run.slope), heading_rad=cut(run.heading_rad), note=run.note)


def _fit_once(veh: Vehicle, runs: list[CoastRun], fit_wind: bool | None, max_iter: int) -> CoastFit:
    started = time.perf_counter()
    opposite = _wind_axis(runs)
    fit_wind = opposite if fit_wind is None else fit_wind
    theta = np.concatenate([[veh.c_a0, veh.c_r0], [float(r.speed_mps[0]) for r in runs], [0.0] if fit_wind else []])
    lam = 1e-3
    ev = _evaluate(veh, runs, theta, fit_wind)
    ssr = ev.ssr
    it = 0
    while it < max_iter:
        it += 1
        scale = np.sqrt(np.diag(ev.jtj)) + 1e-30
        a = ev.jtj / np.outer(scale, scale)
        try:
            step = np.linalg.solve(a + lam * np.eye(a.shape[0]), ev.jtr / scale) / scale
        except np.linalg.LinAlgError:
            break
        trial = theta + step
        trial[:2] = np.maximum(trial[:2], 1e-6)  # drag and rolling resistance stay positive (eq. 11)
        ev2 = _evaluate(veh, runs, trial, fit_wind)
        s2 = ev2.ssr
        if s2 <= ssr:
            # converged when the step is below 1e-3 of each parameter's own σ: further digits are noise
            sd = np.sqrt(np.abs(np.diag(np.linalg.pinv(ev.jtj))) * s2 / max(ev.res.size - theta.size, 1))
            converged = ssr - s2 <= 1e-12 * max(ssr, 1e-30) or np.all(np.abs(step) <= 1e-3 * sd + 1e-12)
            theta, ev, ssr = trial, ev2, s2
            lam = max(lam / 10, 1e-9)
            if converged:
                break
        else:
            lam *= 10
            if lam > 1e8:
                break
    res, fitted = ev.res, ev.fitted
    n, p = res.size, theta.size
    if n <= p + 2:
        raise BiroInputError(f"{n} samples for {p} parameters: the runs are too short to fit")
    s2 = ssr / (n - p)
    by_run, row = [], 0
    for r in runs:
        by_run.append(res[row:row + r.t_s.size])
        row += r.t_s.size
    r1 = _lag1(by_run)
    inflate = (1 + r1) / (1 - r1) if 0 < r1 < 0.999 else (1.0 if r1 <= 0 else 1e3)
    s2 *= inflate
    jtj = ev.jtj
    try:
        cov = s2 * np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.inf)
    sig = np.sqrt(np.abs(np.diag(cov)))
    corr = float(cov[0, 1] / (sig[0] * sig[1])) if sig[0] > 0 and sig[1] > 0 else float("nan")
    notes = []
    if r1 > 0.2:
        notes.append(f"the speed residuals are correlated (lag-1 {r1:.2f}): σ inflated by {math.sqrt(inflate):.2f}")
    for name, value in (("C_a", theta[0]), ("C_r", theta[1])):
        if value <= 1e-5:
            notes.append(f"{name} fell to zero: the runs do not follow eq. 10 (an unlogged grade or wind, traction?)")
    if not fit_wind:
        notes.append("no runs in opposite directions (with a heading): a steady wind is not separated from C_a")
    elapsed = 1000.0 * (time.perf_counter() - started)
    weights = _weights(ev.blocks)
    return CoastFit(
        c_a=float(theta[0]), c_r=float(theta[1]), sigma_c_a=float(sig[0]), sigma_c_r=float(sig[1]), corr=corr,
        wind_mps=float(theta[-1]) if fit_wind else None, sigma_wind_mps=float(sig[-1]) if fit_wind else None,
        v0=[float(x) for x in theta[2:2 + len(runs)]], cov=cov, info=jtj / s2, noise_mps=math.sqrt(s2),
        rmse_speed_mps=math.sqrt(ssr / n), fit_ms=elapsed, runs=runs, fitted=fitted, iterations=it, notes=notes,
        weights=weights,
    )


def _reduced(blk: np.ndarray) -> np.ndarray:
    """Information of one run on the shared parameters (C_a, C_r, (w)), its own start speed (column 2)
    eliminated: the Schur complement of JᵀJ."""
    shared = [c for c in range(blk.shape[1]) if c != 2]
    jc, jv = blk[:, shared], blk[:, 2]
    return jc.T @ jc - np.outer(jc.T @ jv, jv @ jc) / max(float(jv @ jv), 1e-300)


def _weights(blocks: list[np.ndarray]) -> list[float]:
    """Each run's share of the information on C_a, its own start speed eliminated."""
    info = [max(float(_reduced(b)[0, 0]), 0.0) for b in blocks]
    total = sum(info)
    return [i / total if total > 0 else 1.0 / len(blocks) for i in info]


# --- advice: which runs to drive -----------------------------------------------------------------


@dataclass
class Plan:
    """Extra runs to drive: `pairs` × (one each way), flat, v_hi → v_lo, and the C_a they reach."""

    pairs: int
    v_hi_mps: float
    v_lo_mps: float
    distance_m: float
    dt_s: float
    noise_mps: float
    half_width_now: float
    half_width_after: float
    text: str


def flat_run(veh: Vehicle, c_a: float, c_r: float, mass_kg: float, rho: float, v_hi: float, v_lo: float,
             dt: float, name: str = "planned", heading_rad: float | None = None) -> CoastRun:
    """A noise-free flat coast-down v_hi → v_lo at sampling dt, by the fit's own closed form (for planning)."""
    a = veh.g * c_r
    b = 0.5 * rho * c_a * veh.frontal_area_m2 / mass_kg
    s, k = math.sqrt(a / b), math.sqrt(a * b) / veh.rotating_mass_factor
    duration = (math.atan(v_hi / s) - math.atan(v_lo / s)) / k
    t = np.arange(0.0, duration + 1e-9, dt)
    v = s * np.tan(math.atan(v_hi / s) - k * t)
    heading = None if heading_rad is None else np.full(t.size, heading_rad)
    return CoastRun(name=name, t_s=t, speed_mps=v, mass_kg=mass_kg, air_density=rho, heading_rad=heading)


def _pair_info(veh, fit: CoastFit, c_a, c_r, v_hi, v_lo, dt, noise) -> tuple[np.ndarray, float]:
    """Information on (C_a, C_r, w) of one pair of flat runs (each way) if the car had c_a, c_r; start speeds
    eliminated (Schur complement). Also the distance one such run needs."""
    mass = float(np.mean([r.mass_kg for r in fit.runs]))
    rho = float(np.mean([r.air_density for r in fit.runs]))
    info = np.zeros((3, 3))
    dist = 0.0
    for heading in (0.0, math.pi):
        run = flat_run(veh, c_a, c_r, mass, rho, v_hi, v_lo, dt, heading_rad=heading)
        run.wind_cos = np.cos(run.heading_rad)
        blk = _evaluate(veh, [run], np.array([c_a, c_r, v_hi, 0.0]), True).blocks[0]
        info += _reduced(blk) / noise**2
        dist = float(np.sum(0.5 * (run.speed_mps[1:] + run.speed_mps[:-1]) * np.diff(run.t_s)))
    return info, dist


def _plausible_cars(fit: CoastFit) -> list[tuple[float, float]]:
    """The estimate and the two ends of its 95 % interval along C_a (C_r following the correlation), inside
    the catalog's bounds: the planned runs must do for any car the data still allow."""
    from biro_core.effects import Aero, Rolling

    a_lo, a_hi = Aero.param("c_a").lower, Aero.param("c_a").upper
    r_lo, r_hi = Rolling.param("c_r").lower, Rolling.param("c_r").upper
    out = [(fit.c_a, fit.c_r)]
    if np.all(np.isfinite(fit.cov[:2, :2])) and fit.sigma_c_a > 0:
        shift = Z95_1D * fit.cov[:2, 0] / fit.sigma_c_a  # C_a moves 1.96σ, C_r its regression on C_a
        for sign in (-1.0, 1.0):
            c_a = float(np.clip(fit.c_a + sign * shift[0], a_lo, a_hi))
            c_r = float(np.clip(fit.c_r + sign * shift[1], r_lo, r_hi))
            out.append((c_a, c_r))
    return out


def advise(veh: Vehicle, fit: CoastFit, target: float = TARGET_CA_95) -> Plan:
    """The runs that pin C_a to ±target at 95 %: pairs of flat runs added to the fit's own information.

    The runs' information is computed for the estimate and for the ends of its 95 % interval; the plan
    must reach the target for the worst of them (a first run that overestimates C_a would else plan
    too few runs)."""
    dt = float(np.median(np.concatenate([np.diff(r.t_s) for r in fit.runs])))
    noise = fit.noise_mps
    cov_cc = fit.cov[:2, :2]
    now = Z95_1D * fit.sigma_c_a
    prior = np.zeros((3, 3))
    if np.all(np.isfinite(cov_cc)):
        prior[:2, :2] = np.linalg.inv(cov_cc)
    v_hi = min(veh.top_speed_mps, 32.0)  # 115 km/h at most, as the EPA coast-down
    if now <= target:
        return Plan(0, v_hi, 0.0, 0.0, dt, noise, now, now,
                    f"C_a is known to ±{now:.3f} (95 %): the ±{target:.2f} target is reached, no more runs needed")
    cars = _plausible_cars(fit)
    best = None
    for v_lo_kmh in (15.0, 10.0, 5.0):
        v_lo = v_lo_kmh / 3.6
        infos = [_pair_info(veh, fit, c_a, c_r, v_hi, v_lo, dt, noise) for c_a, c_r in cars]
        for pairs in range(1, MAX_PLAN_PAIRS + 1):
            try:
                after = max(Z95_1D * math.sqrt(np.linalg.inv(prior + pairs * info)[0, 0]) for info, _d in infos)
            except np.linalg.LinAlgError:
                continue
            if after <= PLAN_MARGIN * target:
                if best is None or pairs < best.pairs:
                    best = Plan(pairs, v_hi, v_lo, infos[0][1], dt, noise, now, after, "")
                break
    if best is None:
        return Plan(0, v_hi, 5 / 3.6, 0.0, dt, noise, now, now,
                    f"C_a is known to ±{now:.2f} (95 %); even {2 * MAX_PLAN_PAIRS} more flat runs at this noise "
                    f"({noise:.3f} m/s) would not bring it to ±{target:.2f}: measure the speed more precisely")
    best.text = (f"C_a is known to ±{now:.2f} (95 %); {2 * best.pairs} more runs {3.6 * best.v_hi_mps:.0f} → "
                 f"{3.6 * best.v_lo_mps:.0f} km/h on flat road (about {best.distance_m:.0f} m each), one each way, "
                 f"bring it to ±{target:.2f} (±{best.half_width_after:.3f} expected at worst)")
    return best


def ellipse_95(fit: CoastFit, points: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """The C_a–C_r 95 % confidence ellipse (χ², 2 degrees of freedom) from the fit's covariance."""
    cov = fit.cov[:2, :2]
    vals, vecs = np.linalg.eigh(cov)
    ang = np.linspace(0, 2 * math.pi, points)
    circle = np.stack([np.cos(ang), np.sin(ang)])
    pts = vecs @ (np.sqrt(np.maximum(vals, 0) * CHI2_95_2D)[:, None] * circle)
    return fit.c_a + pts[0], fit.c_r + pts[1]


def to_json(fit: CoastFit, plan: Plan) -> dict:
    """Contract §9 fields, plus the wind and each run's details."""
    return {
        "c_a": round(fit.c_a, 5), "c_r": round(fit.c_r, 6),
        "sigma_c_a": round(fit.sigma_c_a, 5), "sigma_c_r": round(fit.sigma_c_r, 6),
        "corr": round(fit.corr, 4), "runs": len(fit.runs),
        "rmse_speed_mps": round(fit.rmse_speed_mps, 5), "fit_ms": round(fit.fit_ms, 3),
        "advice": plan.text,
        "wind_mps": None if fit.wind_mps is None else round(fit.wind_mps, 4),
        "sigma_wind_mps": None if fit.sigma_wind_mps is None else round(fit.sigma_wind_mps, 4),
        "noise_mps": round(fit.noise_mps, 5),
        "run_details": [
            {"name": r.name, "v_start_mps": round(v0, 4), "v_end_mps": round(float(f[-1]), 4),
             "duration_s": round(float(r.t_s[-1]), 3), "samples": int(r.t_s.size),
             "integrator": "closed form" if _closed_form_ok(r) else "rk4", "weight": round(wt, 4), "note": r.note}
            for r, v0, f, wt in zip(fit.runs, fit.v0, fit.fitted, fit.weights)
        ],
        "notes": fit.notes,
    }


def plot(fit: CoastFit, path: str) -> None:
    """Speed vs time measured and fitted, the residuals, and the C_a–C_r 95 % ellipse (Agg, no pyplot)."""
    from pathlib import Path

    from biro_core.plots import COLORS, new_figure, png_bytes

    fig, (ax_v, ax_r, ax_e) = new_figure(13.0, 3.6, rows=1, cols=3)
    for k, (r, f) in enumerate(zip(fit.runs, fit.fitted)):
        ax_v.plot(r.t_s, 3.6 * r.speed_mps, ".", ms=2, color=COLORS["measured"], label="measured" if k == 0 else None)
        ax_v.plot(r.t_s, 3.6 * f, "-", lw=1.2, color=COLORS["modeled"], label="fitted" if k == 0 else None)
        ax_r.plot(r.t_s, r.speed_mps - f, ".", ms=2, label=r.name)
    ax_v.set(xlabel="time in run (s)", ylabel="speed (km/h)", title=f"{len(fit.runs)} coast-down run(s)")
    ax_v.legend(fontsize=8)
    ax_r.axhline(0.0, color="#444", lw=0.8)
    ax_r.set(xlabel="time in run (s)", ylabel="measured − fitted (m/s)", title=f"RMSE {fit.rmse_speed_mps:.3f} m/s")
    if len(fit.runs) <= 8:
        ax_r.legend(fontsize=7)
    ex, ey = ellipse_95(fit)
    ax_e.plot(ex, ey, color=COLORS["candidate"])
    ax_e.plot([fit.c_a], [fit.c_r], "o", color=COLORS["candidate"])
    ax_e.set(xlabel="C_a", ylabel="C_r",
             title=f"95 %: C_a {fit.c_a:.3f} ± {Z95_1D * fit.sigma_c_a:.3f}, corr {fit.corr:+.2f}")
    Path(path).write_bytes(png_bytes(fig))
