"""Calibrating a profile's parameters on several rides (bounded least squares on battery power).

All rides are fitted jointly: the residual of each sample is weighted by its duration, so every
second of driving counts the same whichever ride it comes from. Bounds are the parameters' physical
ranges from the catalog; the result says how well each parameter was determined (its sensitivity)
and how each ride's energy error changed.
"""

from __future__ import annotations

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
