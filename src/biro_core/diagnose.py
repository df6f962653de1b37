"""Diagnosis: compare the model with a measured ride, find where it fails, rank the missing effects.

Method (each choice says why):
- The residual is measured minus modeled battery terminal power, weighted by sample time
  (irregular sampling counts by duration, not by row).
- Each catalog effect not in the model is a candidate. Its free parameters are fitted by bounded
  least squares (scipy `least_squares`, bounds = the parameter's physical range) on the ride, with
  several starts where the signature is periodic (wind direction). Because every effect has its own
  signature — constant power (aux_load), ∝ m·(a + g·C_r + g·sin α)·v (extra_mass), ∝ v_air² with
  the sign flipping with the heading on an out-and-back ride (wind), ∝ road load × cold (cold road
  load), ∝ ω and T² (motor losses) — the fitted effects compete on shape, not only on size.
- Significance must not reward over-fitting and must hold on rides the model already explains:
  (1) a BIC on the *effective* sample count (residuals are correlated in time; n_eff = duration /
  2τ, τ the integrated autocorrelation time of the base residual) — ΔBIC < −10, or instead a
  held-out gain ≥ 10 % (a real trip's residual wanders for minutes: ~10 effective samples);
  (2) held-out validation: the ride is cut into alternating blocks A/B; the effect fitted on A must
  lower the error on B and vice versa, and lower the total held-out error by ≥ 2 %;
  (3) the effect must matter: it lowers the RMSE by ≥ 3 %, or it changes the ride's energy by ≥ 3 %
  and by more than 3 standard errors of the mean residual (a heater on a real car: kilowatts of
  second-to-second noise hide a constant kilowatt in the RMSE, not in the energy).
- An effect whose inputs the ride lacks (no slope, heading or temperature) or whose parameters the
  ride cannot separate (near-zero sensitivity) is reported as not judged, never guessed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from biro_core.atmosphere import ZERO_C_K
from biro_core.effects import CATALOG, effect_class
from biro_core.errors import BiroInputError
from biro_core.fit import fit_profile
from biro_core.model import Model
from biro_core.residuals import energy_error_pct, rmse_w, terminal_power, weighted_sse
from biro_core.ride import PreparedRide
from biro_core.seams import ride_seams, worst_stretches

# effects that replace others (never candidates while those are in the model), and effects that do not
# change the battery's terminal power (judged from the voltage, not from power)
EXCLUSIVE: dict[str, set[str]] = {
    "road_load": {"rolling", "aero"},
    "rolling": {"road_load"},
    "aero": {"road_load"},
    "drive_efficiency": {"motor_losses", "drive_map"},
    "motor_losses": {"drive_efficiency", "drive_map"},
    "drive_map": {"motor_losses", "drive_efficiency"},
}
NOT_POWER = {"battery_resistance", "battery_resistance_temp"}  # they move the voltage, not V·I
# alternative forms of an effect a profile chooses when it is calibrated (`biro fit`), never named as a missing
# effect: with six parameters the loss map would out-fit the two-parameter motor_losses on every ride
FORMS = {"drive_map"}
NEEDS = {"grade": "slope", "wind": None, "cold_road_load": "ambient_temp"}
DELTA_BIC_MAX = -10.0
CV_GAIN_MIN = 0.02
RMSE_GAIN_MIN = 0.03
ENERGY_GAIN_MIN = 0.03
CV_GAIN_STRONG = 0.10


@dataclass
class FitResult:
    values: dict[str, float]
    power: np.ndarray
    sse: float
    sensitivity: dict[str, float]  # RMS change of power per 10 % of the parameter's range, W


def free_params(name: str) -> list:
    return [p for p in effect_class(name).params if p.fit]


def _starts(name: str, params: list) -> list[np.ndarray]:
    base = np.array([p.default for p in params], dtype=float)
    if name == "wind":
        return [np.array([3.0, d]) for d in (0.0, 90.0, 180.0, 270.0)]
    return [base]


def fit_effect(
    model: Model, ride: PreparedRide, name: str, mask: np.ndarray | None = None, given: dict[str, float] | None = None
) -> FitResult:
    """Add effect `name` to `model` and fit its free parameters on the ride (or the masked part)."""
    params = [p for p in free_params(name) if not given or p.name not in given]
    inputs, meas, w = ride.inputs, ride.measured_power, ride.weights
    if mask is not None:
        inputs, meas, w = inputs.subset(mask), meas[mask], w[mask]
    sw = np.sqrt(w)
    fixed = dict(given or {})

    def model_for(x: np.ndarray) -> Model:
        return model.with_effect(name, {**fixed, **{p.name: float(v) for p, v in zip(params, x)}})

    if not params:
        m = model_for(np.zeros(0))
        pw = terminal_power(m, inputs)
        return FitResult(dict(m.values[name]), pw, float(np.sum(w * (meas - pw) ** 2)), {})

    lower = np.array([p.lower for p in params])
    upper = np.array([p.upper for p in params])
    scale = upper - lower

    def resid(x: np.ndarray) -> np.ndarray:
        return sw * (meas - terminal_power(model_for(x), inputs))

    best = None
    for x0 in _starts(name, params):
        x0 = np.clip(x0, lower + 1e-9 * scale, upper - 1e-9 * scale)
        sol = least_squares(
            resid, x0, bounds=(lower, upper), x_scale=scale / 10.0, method="trf", diff_step=1e-4, max_nfev=60
        )
        if best is None or sol.cost < best.cost:
            best = sol
    m = model_for(best.x)
    pw = terminal_power(m, inputs)
    # sensitivity: RMS power change per 10 % of each parameter's range (0 → the ride cannot tell it)
    sens = {}
    tot_w = float(np.sum(w)) or 1.0
    for j, p in enumerate(params):
        x = best.x.copy()
        x[j] = x[j] + 0.1 * scale[j] if x[j] + 0.1 * scale[j] <= upper[j] else x[j] - 0.1 * scale[j]
        diff = terminal_power(model_for(x), inputs) - pw
        sens[p.name] = float(np.sqrt(np.sum(w * diff * diff) / tot_w))
    return FitResult(dict(m.values[name]), pw, float(np.sum(w * (meas - pw) ** 2)), sens)


@dataclass
class Candidate:
    effect: str
    significant: bool
    params: dict[str, float]
    rmse_power_w_after: float
    energy_error_pct_after: float
    judged: bool = True
    reason: str = ""
    delta_bic: float = math.nan
    cv_gain: float = math.nan
    sensitivity: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "effect": self.effect,
            "significant": bool(self.significant),
            "params": {k: round(v, 6) for k, v in self.params.items()},
            "rmse_power_w_after": _round(self.rmse_power_w_after),
            "energy_error_pct_after": _round(self.energy_error_pct_after),
            "judged": self.judged,
            "reason": self.reason,
            "delta_bic": _round(self.delta_bic),
            "heldout_gain": _round(self.cv_gain, 4),
            "sensitivity_w": {k: _round(v) for k, v in self.sensitivity.items()},
        }


def _round(x: float, nd: int = 2) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


@dataclass
class Added:
    effect: str
    params: dict[str, float]
    fitted: bool
    rmse_before: float
    rmse_after: float
    energy_error_pct_before: float
    energy_error_pct_after: float


@dataclass
class Diagnosis:
    model: Model
    ride: PreparedRide
    modeled_power: np.ndarray
    rmse_power_w: float
    energy_error_pct: float
    candidates: list[Candidate]
    added: list[Added]
    base_power: np.ndarray  # before any --add
    n_eff: float
    notes: list[str]
    failures: dict[str, Any]

    @property
    def residual(self) -> np.ndarray:
        return self.ride.measured_power - self.modeled_power

    def to_json(self) -> dict[str, Any]:
        ride = self.ride
        return {
            "model": {
                "effects": self.model.names,
                "profile": self.model.profile.name,
                "params": {k: {p: round(v, 6) for p, v in d.items()} for k, d in self.model.values.items()},
            },
            "fit": {
                "rmse_power_w": _round(self.rmse_power_w),
                "energy_error_pct": _round(self.energy_error_pct),
                "measured_energy_wh": _round(ride.measured_energy_j / 3600.0),
                "modeled_energy_wh": _round(float(np.sum(ride.weights * self.modeled_power)) / 3600.0),
            },
            "candidates": [c.to_json() for c in self.candidates],
            "added": [
                {
                    "effect": a.effect,
                    "params": {k: round(v, 6) for k, v in a.params.items()},
                    "fitted": a.fitted,
                    "rmse_power_w_before": _round(a.rmse_before),
                    "rmse_power_w_after": _round(a.rmse_after),
                    "energy_error_pct_before": _round(a.energy_error_pct_before),
                    "energy_error_pct_after": _round(a.energy_error_pct_after),
                }
                for a in self.added
            ],
            "ride": {
                "source": ride.telemetry.source,
                "duration_s": _round(ride.duration_s, 1),
                "distance_m": _round(float(ride.distance[-1] - ride.distance[0]), 1),
                "samples": int(ride.inputs.t_s.size),
                "slope_source": ride.slope_source,
                "available": sorted(ride.available),
                "effective_samples": _round(self.n_eff, 1),
            },
            "failures": self.failures,
            "notes": self.notes,
        }


def effective_samples(ride: PreparedRide, residual: np.ndarray) -> float:
    """Duration over twice the integrated autocorrelation time of the residual (≥ 1)."""
    t = ride.inputs.t_s
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    r = np.interp(grid, t, residual)
    r = r - r.mean()
    n = r.size
    if n < 8 or not np.any(r):
        return float(max(n, 1))
    spec = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(spec * np.conj(spec))[:n]
    ac = ac / ac[0]
    neg = np.flatnonzero(ac < 0.05)
    cut = int(neg[0]) if neg.size else n
    tau = dt * (0.5 + float(np.sum(ac[1:cut])))
    return float(max(1.0, (t[-1] - t[0]) / max(2.0 * tau, dt)))


def _blocks(ride: PreparedRide, n_blocks: int = 10) -> np.ndarray:
    """Alternating time blocks A (True) / B (False), each ≥ 30 s."""
    t = ride.inputs.t_s
    length = max(30.0, (t[-1] - t[0]) / n_blocks)
    return (np.floor((t - t[0]) / length).astype(int) % 2) == 0


def judge_inputs(ride: PreparedRide, name: str) -> str:
    """Why effect `name` cannot be judged on this ride ('' if it can)."""
    if name in ("grade",) and "slope" not in ride.available:
        return "the ride has no usable elevation profile (or is flat): grade cannot be judged"
    if name == "cold_road_load":
        if "ambient_temp" not in ride.available:
            return "no ambient_temp_c: cold_road_load cannot be judged"
        tk = ride.inputs.ambient_temp_k
        if tk is not None and np.nanmax(293.15 - tk) <= 0.5:
            return "ambient temperature ≥ 20 °C throughout: cold_road_load has nothing to act on"
    return ""


def candidate_names(model: Model) -> list[str]:
    out = []
    for name in CATALOG:
        if model.has(name) or name in NOT_POWER or name in FORMS:
            continue
        if EXCLUSIVE.get(name, set()) & set(model.names):
            continue
        out.append(name)
    return out


def evaluate_candidate(model: Model, ride: PreparedRide, name: str, base_power: np.ndarray, n_eff: float) -> Candidate:
    rmse0 = rmse_w(ride, base_power)
    reason = judge_inputs(ride, name)
    if reason:
        return Candidate(name, False, {}, rmse0, energy_error_pct(ride, base_power), judged=False, reason=reason)
    full = fit_effect(model, ride, name)
    params = {p.name: full.values[p.name] for p in free_params(name)}
    rmse1 = rmse_w(ride, full.power)
    e_after = energy_error_pct(ride, full.power)
    sse0 = weighted_sse(ride, base_power)
    k = len(params)
    delta_bic = n_eff * math.log(max(full.sse, 1e-12) / max(sse0, 1e-12)) + k * math.log(max(n_eff, 2.0))
    # held-out: fit on A, test on B and the reverse
    a = _blocks(ride)
    folds_ok, sse_cv, sse_cv0 = [], 0.0, 0.0
    for train in (a, ~a):
        test = ~train
        if train.sum() < 20 or test.sum() < 20:
            continue
        fit_tr = fit_effect(model, ride, name, mask=train) if k else full
        m_tr = model.with_effect(name, fit_tr.values)
        p_test = terminal_power(m_tr, ride.inputs.subset(test))
        r1 = float(np.sum(ride.weights[test] * (ride.measured_power[test] - p_test) ** 2))
        r0 = float(np.sum(ride.weights[test] * (ride.measured_power[test] - base_power[test]) ** 2))
        folds_ok.append(r1 < r0)
        sse_cv += r1
        sse_cv0 += r0
    cv_gain = 1.0 - sse_cv / sse_cv0 if sse_cv0 > 0 else 0.0
    rmse_gain = 1.0 - rmse1 / rmse0 if rmse0 > 0 else 0.0
    dead = [p for p, s in full.sensitivity.items() if s < 1e-3 * max(rmse0, 1.0)]
    matters = rmse_gain >= RMSE_GAIN_MIN or _energy_matters(ride, base_power, full.power, rmse0, n_eff)
    # a real car's residual wanders for minutes (traffic, a heater settling), so one trip holds only ~10
    # effective samples and ΔBIC cannot pass; a strong held-out gain in both halves is evidence enough
    strong_heldout = cv_gain >= CV_GAIN_STRONG
    significant = (
        (delta_bic < DELTA_BIC_MAX or strong_heldout)
        and bool(folds_ok)
        and all(folds_ok)
        and cv_gain >= CV_GAIN_MIN
        and matters
        and not dead
    )
    if dead:
        reason = f"the ride cannot separate {', '.join(dead)} (no sensitivity)"
    elif significant:
        reason = f"explains {100 * cv_gain:.0f} % of the held-out squared residual"
    else:
        why = []
        if delta_bic >= DELTA_BIC_MAX:
            why.append(f"ΔBIC {delta_bic:+.0f} (needs < {DELTA_BIC_MAX:.0f})")
        if not folds_ok or not all(folds_ok) or cv_gain < CV_GAIN_MIN:
            why.append(f"held-out gain {100 * cv_gain:.1f} % (needs ≥ {100 * CV_GAIN_MIN:.0f} % in both halves)")
        if not matters:
            why.append(f"RMSE falls only {100 * rmse_gain:.1f} % and the energy changes less than its noise floor")
        reason = "not supported by the residual: " + "; ".join(why)
    return Candidate(name, significant, params, rmse1, e_after, True, reason, delta_bic, cv_gain, full.sensitivity)


def _energy_matters(ride: PreparedRide, before: np.ndarray, after: np.ndarray, rmse0: float, n_eff: float) -> bool:
    """Whether an effect changes the ride's energy beyond its noise floor (test 3, second arm).

    On a real car the second-to-second residual (driver, wind gusts, traffic) is kilowatts, so a heater's
    constant kilowatt lowers the RMSE by only a few per cent while it is a third of the trip's energy. The
    floor: the mean power changes by more than 3 standard errors of the mean residual (RMSE/√n_eff) and by
    more than ENERGY_GAIN_MIN of the measured energy."""
    e_meas = abs(ride.measured_energy_j)
    d_e = abs(float(np.sum(ride.weights * (after - before))))
    dur = max(ride.duration_s, 1e-9)
    return d_e >= ENERGY_GAIN_MIN * e_meas and d_e / dur >= 3.0 * rmse0 / math.sqrt(max(n_eff, 1.0))


def failures(ride: PreparedRide, power: np.ndarray) -> dict[str, Any]:
    """Where and when the model fails: the worst stretches and the residual binned by each input."""
    r = ride.measured_power - power
    t = ride.inputs.t_s
    w = ride.weights
    # worst stretches: 30 s windows by mean residual, none across a splice or gap (biro_core.seams)
    seams = ride_seams(t, ride.telemetry.meta, ride.telemetry.columns)
    worst = worst_stretches(t, w, r, seams)
    inp = ride.inputs
    by = {"speed_mps": inp.speed, "accel_mps2": inp.accel, "slope": inp.slope}
    if inp.soc_measured is not None:
        by["soc"] = inp.soc_measured
    if inp.ambient_temp_k is not None:
        by["ambient_temp_c"] = inp.ambient_temp_k - ZERO_C_K
    if inp.heading is not None:
        by["heading_deg"] = np.degrees(inp.heading)
    binned = {}
    for name, x in by.items():
        x = np.asarray(x, dtype=float)
        if not np.isfinite(x).any() or np.nanmax(x) - np.nanmin(x) < 1e-9:
            continue
        edges = np.linspace(np.nanmin(x), np.nanmax(x), 9)
        k = np.clip(np.digitize(x, edges) - 1, 0, 7)
        s = np.bincount(k, weights=w * r, minlength=8)
        ws = np.bincount(k, weights=w, minlength=8)
        binned[name] = [
            {
                "from": round(float(edges[i]), 4),
                "to": round(float(edges[i + 1]), 4),
                "mean_residual_w": round(float(s[i] / ws[i]), 1),
                "share_time": round(float(ws[i] / w.sum()), 3),
            }
            for i in range(8)
            if ws[i] > 0
        ]
    return {"worst_stretches": worst, "seams": [s.as_dict() for s in seams], "residual_by": binned}


def diagnose(ride: PreparedRide, model: Model, add: list[tuple[str, dict[str, float]]] | None = None) -> Diagnosis:
    """Compare, add what was asked (fitting what has no values), then rank the missing effects."""
    notes = list(ride.notes)
    base_power = terminal_power(model, ride.inputs)
    added: list[Added] = []
    for name, values in add or []:
        cls = effect_class(name)
        if model.has(cls.name) and not values:
            raise BiroInputError(f"effect '{cls.name}' is already in the model; give values to change them")
        before = terminal_power(model, ride.inputs)
        missing = [p.name for p in free_params(cls.name) if p.name not in values]
        fitted = bool(missing)
        if fitted:
            reason = judge_inputs(ride, cls.name)
            if reason:
                notes.append(f"--add {cls.name}: {reason}; its defaults are used")
                model = model.with_effect(cls.name, values)
            else:
                fr = fit_effect(model, ride, cls.name, given=values)
                model = model.with_effect(cls.name, fr.values)
        else:
            model = model.with_effect(cls.name, values)
        after = terminal_power(model, ride.inputs)
        added.append(
            Added(
                cls.name,
                dict(model.values[cls.name]),
                fitted,
                rmse_w(ride, before),
                rmse_w(ride, after),
                energy_error_pct(ride, before),
                energy_error_pct(ride, after),
            )
        )
    power = terminal_power(model, ride.inputs)
    n_eff = effective_samples(ride, ride.measured_power - power)
    cands = [evaluate_candidate(model, ride, name, power, n_eff) for name in candidate_names(model)]
    cands.sort(key=lambda c: (not c.significant, not c.judged, -(c.cv_gain if math.isfinite(c.cv_gain) else -9)))
    if any("too short" in n for n in notes):
        for c in cands:
            if c.significant:
                c.significant = False
                c.reason = "the ride is too short to tell effects apart; " + c.reason
    return Diagnosis(
        model=model,
        ride=ride,
        modeled_power=power,
        rmse_power_w=rmse_w(ride, power),
        energy_error_pct=energy_error_pct(ride, power),
        candidates=cands,
        added=added,
        base_power=base_power,
        n_eff=n_eff,
        notes=notes,
        failures=failures(ride, power),
    )


@dataclass
class JointCandidate:
    """A candidate effect judged on several rides at once (one parameter set for all of them)."""

    effect: str
    significant: bool
    params: dict[str, float]
    rides_judged: int
    delta_bic: float  # summed over rides on their effective samples
    heldout_gain: float  # 1 − held-out SSE / base SSE, fitted on the other rides' folds
    rides_improved_heldout: int  # rides whose held-out SSE fell
    energy_error_pct_before: dict[str, float]
    energy_error_pct_after: dict[str, float]
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "effect": self.effect,
            "significant": bool(self.significant),
            "params": {k: round(v, 6) for k, v in self.params.items()},
            "rides_judged": self.rides_judged,
            "delta_bic": _round(self.delta_bic),
            "heldout_gain": _round(self.heldout_gain, 4),
            "rides_improved_heldout": self.rides_improved_heldout,
            "energy_error_pct_before": {k: _round(v) for k, v in self.energy_error_pct_before.items()},
            "energy_error_pct_after": {k: _round(v) for k, v in self.energy_error_pct_after.items()},
            "reason": self.reason,
        }


def diagnose_rides(
    rides: list[tuple[str, PreparedRide]], model: Model, n_folds: int = 4, names: list[str] | None = None
) -> list[JointCandidate]:
    """Rank the missing effects on several rides at once: each candidate gets ONE parameter set for all rides.

    Why: an effect that is real (cold tyres, a heater) must explain every ride with the same physics; one
    that only soaks up each ride's noise needs a different value per ride and fails across rides.
    Significance: ΔBIC summed over the rides' effective samples < −10; held out by rides (the rides are cut
    into `n_folds` groups; fitted on the others, the effect must lower the squared error of the held-out
    group's rides in total by ≥ 2 % and in at least two rides of three).
    """
    if not rides:
        raise BiroInputError("no rides to diagnose")
    out: list[JointCandidate] = []
    base = {n: terminal_power(model, r.inputs) for n, r in rides}
    sse0 = {n: weighted_sse(r, base[n]) for n, r in rides}
    neff = {n: effective_samples(r, r.measured_power - base[n]) for n, r in rides}
    for name in names or candidate_names(model):
        # across rides an effect must have what it acts on in every ride it is judged on: without a heading a
        # "wind" is one headwind on every trip of a season, which is no wind but a disguised road load
        needs = {"ambient_temp_c": "ambient_temp"}
        usable = [
            (n, r)
            for n, r in rides
            if not judge_inputs(r, name) and all(needs.get(x, x) in r.available for x in effect_class(name).needs)
        ]
        params = free_params(name)
        if not usable or not params:
            continue
        free = [(name, p.name) for p in params]
        start = model.with_effect(name)
        full = fit_profile(start, usable, free)
        m1 = full.model
        sse1 = {n: weighted_sse(r, terminal_power(m1, r.inputs)) for n, r in usable}
        n_tot = sum(neff[n] for n, _ in usable)
        dbic = sum(neff[n] * math.log(max(sse1[n], 1e-12) / max(sse0[n], 1e-12)) for n, _ in usable)
        dbic += len(free) * math.log(max(n_tot, 2.0))
        folds = [usable[i :: min(n_folds, len(usable))] for i in range(min(n_folds, len(usable)))]
        held, held0, improved = 0.0, 0.0, 0
        for k, test in enumerate(folds):
            train = [x for j, f in enumerate(folds) if j != k for x in f]
            m_tr = fit_profile(start, train, free).model if train else m1
            for n, r in test:
                s = weighted_sse(r, terminal_power(m_tr, r.inputs))
                held += s
                held0 += sse0[n]
                improved += s < sse0[n]
        gain = 1.0 - held / held0 if held0 > 0 else 0.0
        sig = dbic < DELTA_BIC_MAX and gain >= CV_GAIN_MIN and 3 * improved >= 2 * len(usable)
        why = (
            f"one set of values explains {100 * gain:.0f} % of the held-out squared residual, better in "
            f"{improved} of {len(usable)} held-out rides"
        )
        e0 = {rf.name: rf.energy_error_pct_before for rf in full.rides}
        e1 = {rf.name: rf.energy_error_pct_after for rf in full.rides}
        out.append(
            JointCandidate(
                name, sig, dict(full.values[name]), len(usable), dbic, gain, improved, e0, e1,
                why if sig else "not supported across rides: " + why + f", ΔBIC {dbic:+.0f}",
            )
        )
    out.sort(key=lambda c: (not c.significant, -c.heldout_gain))
    return out
