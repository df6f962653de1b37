"""Online refinement: a Kalman filter (filterpy) over what the route could not tell, read from the residual.

States x (random walks; x = 0 is the before-the-ride prediction):
- x[0] extra auxiliary power, W (a heater switched on, a cold cabin, the 12 V network): mean-reverting
  with AUX_TAU_S (a cabin warmed up needs less), in the filter and in the forecast of the rest;
- x[1] road-load factor − 1 (wet road, tyres, wind): multiplies the road-load power F_road·v;
- x[2] speed factor − 1: the driver's pace over the planned one.

Measurements, from the samples driven so far:
- every RESIDUAL_WINDOW_S: the mean of measured − modelled battery power − the learned unseen load
  (the residual the dynamics node computes), z = x[0] + x[1]·mean(F_road·v) + noise, R from the
  history's window residuals;
- every SPEED_WINDOW_S: planned over driven time for the distance covered, z = x[2] + noise.

The rest of the ride is re-predicted from the plan's tables (no physics evaluation per update), and
its variance is J·P·Jᵀ (J = ∂E_rest/∂x) plus the part of the before-ride spread the states do not
represent, which shrinks with the energy still to come.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from biro_core.predict.hybrid import (
    AUX_TAU_S,
    RESIDUAL_WINDOW_S,
    SPEED_FACTORS,
    Z90,
    Estimate,
    Plan,
    Predictor,
    physics_power,
    range_km,
)
from biro_core.ride import PreparedRide, prepare_ride
from biro_core.telemetry import Telemetry

SPEED_WINDOW_S = 60.0
SIGMA_ROAD = 0.1  # prior spread of the road-load factor
Q_AUX_W2_PER_S = 30.0**2  # how fast the extra aux load may change (a heater switched on: caught in ~1 min)
Q_ROAD_PER_S = 0.002**2
Q_SPEED_PER_S = 0.004**2
R_SPEED = 0.5**2  # one minute's pace against the plan: traffic lights make it noisy
STATE_BAND = 3.0  # prior spreads of the aux and road-load states the forecast ignores (effective_states)
CHECKPOINTS = (0.10, 0.25, 0.50, 0.75, 0.90)


@dataclass
class FilterNoise:
    """The filter's process noise (per second of ride) and the pace measurement's noise: the defaults are
    the tuned constants above; the predictor node holds one it changes at runtime (its tunable parameters),
    read at every window."""

    q_aux_w2_per_s: float = Q_AUX_W2_PER_S
    q_road_per_s: float = Q_ROAD_PER_S
    q_speed_per_s: float = Q_SPEED_PER_S
    r_speed: float = R_SPEED


class OnlineRefiner:
    """Feed it measured windows (`update_power`, `update_speed`); ask it `estimate` at any time."""

    def __init__(self, predictor: Predictor, plan: Plan, noise: FilterNoise | None = None) -> None:
        self.predictor, self.plan = predictor, plan
        self.noise = noise if noise is not None else FilterNoise()
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.x = np.zeros((3, 1))
        kf.P = np.diag([predictor.sigma_aux_w**2, SIGMA_ROAD**2, predictor.sigma_speed**2])
        kf.F = np.eye(3)
        self.kf = kf
        self.p0 = kf.P.copy()
        self.updates = 0

    def _predict_step(self, dt: float) -> None:
        self.kf.F = np.diag([math.exp(-dt / AUX_TAU_S), 1.0, 1.0])
        n = self.noise
        self.kf.Q = np.diag([n.q_aux_w2_per_s, n.q_road_per_s, n.q_speed_per_s]) * dt
        self.kf.predict()

    def update_power(self, residual_w: float, road_power_w: float, dt: float = RESIDUAL_WINDOW_S) -> None:
        """One window: mean residual (measured − modelled − learned load, W) and mean F_road·v (W)."""
        self._predict_step(dt)
        self.kf.update(np.array([[residual_w]]), R=np.array([[self.predictor.residual_var_w2]]),
                       H=np.array([[1.0, road_power_w, 0.0]]))
        self.updates += 1

    def update_speed(self, ratio: float) -> None:
        """One window: planned time / driven time for the distance covered in it (1 = as planned)."""
        self.kf.update(np.array([[ratio - 1.0]]), R=np.array([[self.noise.r_speed]]),
                       H=np.array([[0.0, 0.0, 1.0]]))

    def _jacobian(self, d_now: float, t_now: float) -> np.ndarray:
        x = self.kf.x[:, 0]
        e = self.predictor.nominal_rest(self.plan, d_now, t_now, x)
        steps = (100.0, 0.01, 0.02)
        out = np.zeros(3)
        for i, h in enumerate(steps):
            xh = x.copy()
            xh[i] += h
            out[i] = (self.predictor.nominal_rest(self.plan, d_now, t_now, xh) - e) / h
        return out

    def effective_states(self) -> np.ndarray:
        """The states as the forecast of the rest uses them: the pace in full; the extra aux load and the
        road-load factor only beyond STATE_BAND prior spreads (soft threshold). Measured, leave-one-trip-out
        on the i3 (bench/study_predict.py): extrapolating the early minutes' aux and road-load states over the
        rest of the ride made the 10-25 % checkpoints worse (the cabin's warm-up and the town start do not
        persist); a heater switched on, many spreads beyond anything the history showed, still counts."""
        x = self.kf.x[:, 0].copy()
        prior = np.sqrt(np.diag(self.p0))
        for i in (0, 1):
            band = STATE_BAND * prior[i]
            x[i] = math.copysign(max(0.0, abs(x[i]) - band), x[i])
        return x

    def estimate(self, t_now: float, d_now: float, used_j: float) -> Estimate:
        """The whole ride's energy: what was used so far plus the rest at the filtered states."""
        x = self.effective_states()
        pred, plan = self.predictor, self.plan
        k = plan.stack
        rest = max(0.0, pred.nominal_rest(plan, d_now, t_now, x))
        # before + (used − planned so far, the part that counts: Predictor.used_deviation) + what the states
        # change in the rest; the plan's rest is scaled by the stack's ratio (the rest predicted as the whole
        # was), and with every deviation counted this is 'used so far + the rest'
        fraction = min(1.0, d_now / plan.route.length_m)
        rest_prior = max(0.0, pred.nominal_rest(plan, d_now, t_now, np.zeros(3)))
        before = plan.before.energy_j
        counted, var_dev = pred.used_deviation(fraction, used_j - (before - k * rest_prior), before)
        total = max(before + counted + k * (rest - rest_prior), used_j)
        rest = total - used_j
        j = k * self._jacobian(d_now, t_now)
        # the plan's held-out spread for the rest of the ride from here already holds the usual spread of
        # the loads and the pace (the states' prior): only the states' uncertainty beyond their prior adds
        whole = before
        excess = max(0.0, float(j @ (self.kf.P - self.p0) @ j))
        var = (pred.rest_sigma(fraction) * whole) ** 2 + excess + var_dev
        sd = math.sqrt(max(var, 0.0))
        # range at this ride's predicted mean consumption (the rest's own would swing with each hill and stop)
        rng = range_km(plan.usable_j, total, plan.route.length_m, used_j)
        return Estimate(total, max(used_j, total - Z90 * sd), total + Z90 * sd, rng, fraction=fraction, t_s=t_now)


SPEED_EVERY = int(round(SPEED_WINDOW_S / RESIDUAL_WINDOW_S))  # power windows per pace window


def learned_load_w(predictor: Predictor, plan: Plan, t_s: np.ndarray | float) -> np.ndarray:
    """The learned unseen load (W) at t_s seconds since the start (0 without history: physics only)."""
    t = np.asarray(t_s, dtype=float)
    if predictor.speed is None:
        return np.zeros_like(t)
    load = predictor.loads.power_w(plan.route.ambient_temp_c, np.atleast_1d(t))
    return np.asarray(load, dtype=float).reshape(t.shape)


def apply_window(refiner: OnlineRefiner, index: int, weight_s: float, residual_ws: float, road_ws: float,
                 d_minute_start: float, d_end: float) -> bool:
    """Window `index` (RESIDUAL_WINDOW_S long, counted from the ride's start) into the filter: its sums of
    weight (s), weight × residual (J) and weight × F_road·v (J); after every SPEED_EVERY-th window the pace
    over the minute from `d_minute_start` to `d_end` (m). A window holding less than half its length waits
    (it is skipped; the live feed applies it once complete). The one step of `feed_ride` and the node."""
    if weight_s < 0.5 * RESIDUAL_WINDOW_S:
        return False
    refiner.update_power(residual_ws / weight_s, road_ws / weight_s)
    if (index + 1) % SPEED_EVERY == 0:
        plan = refiner.plan
        t_plan_row = plan.cum_t[int(np.flatnonzero(SPEED_FACTORS == 1.0)[0])]
        planned = float(np.interp(d_end, plan.distance, t_plan_row)
                        - np.interp(d_minute_start, plan.distance, t_plan_row))
        refiner.update_speed(planned / SPEED_WINDOW_S)
    return True


def feed_ride(refiner: OnlineRefiner, ride: PreparedRide) -> tuple[float, float, float]:
    """Run the filter over a prepared (partial) ride; returns (t_now, d_now, energy used so far), SI."""
    pred, plan = refiner.predictor, refiner.plan
    t = ride.inputs.t_s - ride.inputs.t_s[0]
    model_p, road_p = physics_power(pred.model, ride.inputs)
    resid = ride.measured_power - model_p - learned_load_w(pred, plan, t)
    w = ride.weights
    k = np.floor(t / RESIDUAL_WINDOW_S).astype(int)
    n = int(k[-1]) + 1
    sw = np.bincount(k, w, n)
    rs = np.bincount(k, w * resid, n)
    ps = np.bincount(k, w * road_p, n)
    d = ride.distance - ride.distance[0]
    edges_t = np.arange(n + 1) * RESIDUAL_WINDOW_S
    d_at = np.interp(edges_t, t, d)
    for i in range(n):
        apply_window(refiner, i, sw[i], rs[i], ps[i], d_at[max(0, i + 1 - SPEED_EVERY)], d_at[i + 1])
    return float(t[-1]), float(d[-1]), ride.measured_energy_j


def refine(predictor: Predictor, plan: Plan, ride: PreparedRide) -> Estimate:
    """The prediction after the samples of `ride` (the ride so far), from a fresh filter."""
    refiner = OnlineRefiner(predictor, plan)
    t_now, d_now, used = feed_ride(refiner, ride)
    return refiner.estimate(t_now, d_now, used)


def checkpoints(predictor: Predictor, plan: Plan, tel: Telemetry,
                fractions: tuple[float, ...] = CHECKPOINTS) -> tuple[list[Estimate], float]:
    """Predictions at fractions of the route distance, each from only the samples up to that point
    (the ride cut there and prepared again: no smoothing looks ahead), and the measured energy."""
    from biro_core.numerics import cumulative_trapezoid

    full = prepare_ride(tel, predictor.model.profile)
    t = np.asarray(tel.column("t_s"), dtype=float)
    dist = cumulative_trapezoid(np.nan_to_num(np.asarray(tel.column("speed_mps"), dtype=float)), t)
    out = []
    for f in fractions:
        target = f * plan.route.length_m
        k = int(np.searchsorted(dist, target))
        if k >= t.size - 10 or k < 10:
            continue
        part = prepare_ride(tel.select(t <= t[k]), predictor.model.profile)
        est = refine(predictor, plan, part)
        est.fraction = f
        out.append(est)
    return out, full.measured_energy_j


__all__ = ["OnlineRefiner", "FilterNoise", "refine", "checkpoints", "feed_ride", "apply_window", "learned_load_w",
           "range_km", "CHECKPOINTS"]
