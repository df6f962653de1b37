"""Calibrating a profile's parameters on several rides (bounded least squares on battery power).

All rides are fitted jointly: the residual of each sample is weighted by its duration, so every
second of driving counts the same whichever ride it comes from. Bounds are the parameters' physical
ranges from the catalog; the result says how well each parameter was determined (its sensitivity)
and how each ride's energy error changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from biro_core.effects import effect_class
from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.residuals import energy_error_pct, rmse_w, terminal_power
from biro_core.ride import PreparedRide


@dataclass
class RideFit:
    name: str
    energy_error_pct_before: float
    energy_error_pct_after: float
    rmse_before_w: float
    rmse_after_w: float


@dataclass
class ProfileFit:
    values: dict[str, dict[str, float]]  # effect -> param -> fitted value
    initial: dict[str, dict[str, float]]
    rides: list[RideFit] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)
    model: Model | None = None


def parse_free(model: Model, specs: list[str] | None) -> list[tuple[str, str]]:
    """'effect.param' or 'effect' (all its fittable parameters); default: every fittable parameter."""
    out: list[tuple[str, str]] = []
    items = specs or [n for n in model.names]
    for spec in items:
        name, _, param = spec.partition(".")
        cls = effect_class(name)
        if not model.has(cls.name):
            raise BiroInputError(f"--free {spec}: effect '{cls.name}' is not in the model ({', '.join(model.names)})")
        params = [cls.param(param)] if param else [p for p in cls.params if p.fit]
        out += [(cls.name, p.name) for p in params if (cls.name, p.name) not in out]
    if not out:
        raise BiroInputError("nothing to fit: the chosen effects have no fittable parameters")
    return out


def fit_profile(
    model: Model,
    rides: list[tuple[str, PreparedRide]],
    free: list[tuple[str, str]],
    progress=None,
    loss: str = "linear",
    f_scale_w: float = 1000.0,
) -> ProfileFit:
    """Fit the free (effect, param) pairs of `model` jointly on all rides.

    `loss`: scipy's least-squares loss ('linear', 'soft_l1', 'huber', 'cauchy'); a robust loss with
    `f_scale_w` (W) limits what a few badly logged stretches (an auxiliary channel that reads 0 W
    with the heater on, a splice) may pull on parameters that every other second agrees on."""
    if not rides:
        raise BiroInputError("no rides to fit on")
    params = [effect_class(e).param(p) for e, p in free]
    lower = np.array([p.lower for p in params])
    upper = np.array([p.upper for p in params])
    x0 = np.clip(np.array([model.values[e][p] for e, p in free]), lower, upper)
    sqrt_w = [np.sqrt(r.weights) for _n, r in rides]

    def model_for(x: np.ndarray) -> Model:
        m = model.copy()
        for (e, p), v in zip(free, x):
            m.values[e][p] = float(v)
        return m

    calls = [0]

    def resid(x: np.ndarray) -> np.ndarray:
        m = model_for(x)
        calls[0] += 1
        if progress and calls[0] % 10 == 0:
            progress(calls[0])
        return np.concatenate(
            [sw * (r.measured_power - terminal_power(m, r.inputs)) for sw, (_n, r) in zip(sqrt_w, rides)]
        )

    sol = least_squares(
        resid, x0, bounds=(lower, upper), x_scale=(upper - lower) / 10.0, diff_step=1e-4, max_nfev=200,
        loss=loss, f_scale=f_scale_w * float(np.sqrt(np.mean(np.concatenate(sqrt_w) ** 2))),
    )
    fitted = model_for(sol.x)
    out = ProfileFit(
        values={},
        initial={},
        model=fitted,
        at_bound=[
            f"{e}.{p}"
            for (e, p), v, lo, hi in zip(free, sol.x, lower, upper)
            if v <= lo + 1e-6 * (hi - lo) or v >= hi - 1e-6 * (hi - lo)
        ],
    )
    for (e, p), v, v0 in zip(free, sol.x, x0):
        out.values.setdefault(e, {})[p] = float(v)
        out.initial.setdefault(e, {})[p] = float(v0)
    for name, ride in rides:
        p0 = terminal_power(model, ride.inputs)
        p1 = terminal_power(fitted, ride.inputs)
        out.rides.append(
            RideFit(name, energy_error_pct(ride, p0), energy_error_pct(ride, p1), rmse_w(ride, p0), rmse_w(ride, p1))
        )
    return out


# --- R_i against the cell temperature, on the voltage ------------------------------------------------------------
# battery_resistance_temp does not change the terminal power V·I (I²R is lost inside the cells), so `fit_profile`
# cannot see it; the voltage can. Over a short current step the open-circuit voltage does not move, so
# ΔV = −ΔI·R_i(T) holds without knowing the OCV curve (which the profile only guesses).

STEP_LAG_S = 1.0
STEP_MIN_A = 30.0  # steps smaller than this drown in the voltage's quantisation (0.1 V) and noise


@dataclass
class VoltageSteps:
    """Current steps of one ride: ΔV (V) and ΔI (A) over `lag_s`, the cell temperature (K) at each."""

    dv: np.ndarray
    di: np.ndarray
    temp_k: np.ndarray
    n_eff: float  # independent steps: each second of stepping counts once, however fast the log


def voltage_steps(ride: PreparedRide, lag_s: float = STEP_LAG_S, min_di_a: float = STEP_MIN_A) -> VoltageSteps:
    """The ride's current steps |ΔI| > `min_di_a` over `lag_s`; needs the cell temperature (`battery_temp_c`)."""
    if ride.inputs.battery_temp_k is None:
        raise BiroInputError("the ride has no battery_temp_c column: R_i cannot be related to the cell temperature")
    cols = ride.telemetry.columns
    t = np.asarray(cols["t_s"], dtype=float)
    v, i = np.asarray(cols["battery_voltage_v"], dtype=float), np.asarray(cols["battery_current_a"], dtype=float)
    tq = t + lag_s
    dv, di = np.interp(tq, t, v) - v, np.interp(tq, t, i) - i
    keep = (np.abs(di) > min_di_a) & (tq <= t[-1]) & np.isfinite(dv) & np.isfinite(di)
    dt = float(np.median(np.diff(t))) if t.size > 1 else lag_s
    return VoltageSteps(dv[keep], di[keep], np.asarray(ride.inputs.battery_temp_k, dtype=float)[keep],
                        float(keep.sum()) * min(1.0, dt / lag_s))


@dataclass
class ResistanceTempFit:
    """Constant R_i against R_i(T) = R_ref·exp(B·(1/T − 1/T_ref)) (the catalog's battery_resistance_temp)."""

    model: Model  # the model the law is evaluated with (its catalog effect)
    r_const_ohm: float
    r_ref_ohm: float
    activation_k: float
    ref_temp_k: float
    sigma_r_ref_ohm: float
    sigma_activation_k: float
    n_steps: int
    n_eff: float
    sse_const: float
    sse_temp: float

    @property
    def delta_bic(self) -> float:
        """n_eff·ln(SSE_T/SSE_const) + ln(n_eff) for the one extra parameter B; < −10 supports R_i(T)."""
        return self.n_eff * math.log(max(self.sse_temp, 1e-300) / max(self.sse_const, 1e-300)) + math.log(
            max(self.n_eff, 2.0))

    @property
    def rms_const_v(self) -> float:
        return math.sqrt(self.sse_const / max(self.n_steps, 1))

    @property
    def rms_temp_v(self) -> float:
        return math.sqrt(self.sse_temp / max(self.n_steps, 1))

    def rms_on(self, steps: VoltageSteps, temperature: bool = True) -> float:
        """RMS ΔV residual (V) of these fitted values on other steps (held out)."""
        if temperature:
            r = self.r_ref_ohm * _factor(self.model, steps.temp_k, self.activation_k, self.ref_temp_k)
        else:
            r = self.r_const_ohm
        res = steps.dv + steps.di * r
        return float(np.sqrt(np.mean(res * res))) if res.size else math.nan


def _factor(model: Model, temp_k: np.ndarray, activation_k: float, ref_temp_k: float) -> np.ndarray:
    """R_i(T)/R_i(T_ref) by the catalog's `battery_resistance_temp` (the one copy of the law)."""
    from biro_core.effects import RideState
    from biro_core.ops import NUMPY

    m = model.with_effect("battery_resistance_temp", {"activation_k": activation_k, "ref_temp_k": ref_temp_k})
    st = RideState(speed=0.0, accel=0.0, slope=0.0, battery_temp_k=temp_k)
    return np.asarray(m.resistance_factor(st, NUMPY), dtype=float)


def fit_resistance_temp(model: Model, steps: list[VoltageSteps], ref_temp_k: float | None = None) -> ResistanceTempFit:
    """Fit R_i (constant) and R_i(T) (R_ref, B) jointly on the current steps of several rides, within the
    catalog's bounds. σ from the Jacobian, inflated to the effective number of steps (10 Hz samples of one step
    are not independent)."""
    steps = [s for s in steps if s.dv.size]
    if not steps:
        raise BiroInputError("no current steps to fit R_i on")
    dv = np.concatenate([s.dv for s in steps])
    di = np.concatenate([s.di for s in steps])
    tk = np.concatenate([s.temp_k for s in steps])
    n_eff = float(sum(s.n_eff for s in steps))
    r_prm = effect_class("battery_resistance").param("r_i_ohm")
    b_prm = effect_class("battery_resistance_temp").param("activation_k")
    t_ref = effect_class("battery_resistance_temp").param("ref_temp_k").default if ref_temp_k is None else ref_temp_k
    r_const = float(np.clip(-np.sum(dv * di) / np.sum(di * di), r_prm.lower, r_prm.upper))
    sse_const = float(np.sum((dv + di * r_const) ** 2))

    def resid(x: np.ndarray) -> np.ndarray:
        return dv + di * x[0] * _factor(model, tk, float(x[1]), t_ref)

    x0 = np.array([max(r_const, 1e-4), b_prm.default])
    sol = least_squares(resid, x0, bounds=([r_prm.lower, b_prm.lower], [r_prm.upper, b_prm.upper]),
                        x_scale=np.array([0.01, 1000.0]))
    sse_t = float(np.sum(sol.fun**2))
    n = dv.size
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * sse_t / max(n - 2, 1) * (n / max(n_eff, 1.0))
        sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sig = np.full(2, math.inf)
    return ResistanceTempFit(model, r_const, float(sol.x[0]), float(sol.x[1]), float(t_ref), float(sig[0]),
                             float(sig[1]), int(n), n_eff, sse_const, sse_t)
