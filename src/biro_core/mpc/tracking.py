"""Speed tracking (paper 3.3) by real-time iteration: one linearised, condensed QP per step.

Prediction (Euler at the control step h = dt, the force held over each step, as the virtual car):
    v[k+1] = v[k] + dt/(J·m) · (F[k] − R(v[k], s[k]) − b)
with R the model's resistances at zero acceleration (`MpcPhysics.resist`), linearised around the
last plan shifted by one step, and b a force the driver estimates from what the car did (the plant
is not the model: mass, rolling, aero differ). The speeds are then affine in the forces,
v = f + Γ·F, and the cost
    Σ (v[k] − v_ref[k])² + w · Σ ((F[k] − F[k−1]) / (J·m))²
is a dense QP in F alone, with the drive and brake limits of the profile as bounds. v_ref is the cycle's
speed plus the car's distance gap to it closed over a few seconds (`reference.tracked_speed`), so the car also
stops where the cycle stops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biro_core.mpc.boxqp import QpFailure, solve_box_qp
from biro_core.mpc.physics import MpcPhysics
from biro_core.mpc.plan import Plan, SolveFailure
from biro_core.mpc.reference import Reference, tracked_speed


@dataclass
class TrackingWeights:
    """Speed error in (m/s)², force changes in (m/s²)² (per J·m): smooth pedal, tight speed."""

    speed: float = 1.0
    force_change: float = 0.02


class TrackingMpc:
    """The condensed RTI tracking controller on the model's own physics."""

    mode = "track"

    def __init__(self, physics: MpcPhysics, ref: Reference, horizon_s: float, dt: float,
                 weights: TrackingWeights | None = None) -> None:
        self.phys, self.ref, self.dt = physics, ref, dt
        self.n = max(1, int(round(horizon_s / dt)))
        self.w = weights or TrackingWeights()
        self.mass = physics.eff_mass
        self.lin = physics.linearisation(self.n)
        n = self.n
        dmat = np.eye(n) - np.eye(n, k=-1)
        self._wf = self.w.force_change / self.mass**2
        self._dtd = self._wf * (dmat.T @ dmat)
        self._tril = np.tril(np.ones((n, n), dtype=bool))
        self._last: Plan | None = None
        self._active: np.ndarray | None = None

    def target(self, t: np.ndarray, t0: float | None = None, d0: float | None = None) -> np.ndarray:
        """The speed to track at times t (give a `reachable` reference: the cycle within the car's reach), with the
        gap to the reference's distance closed (`tracked_speed`) when the car's (t0, d0) is given."""
        if t0 is None or d0 is None:
            return self.ref.speed(t)
        return tracked_speed(self.ref, t, t0, d0)

    def nominal(self, v0: float, t0: float) -> np.ndarray:
        """Speeds v̄[0..N−1] to linearise around: the last plan shifted, else the reference."""
        n, last = self.n, self._last
        if last is not None:
            k = int(round((t0 - last.t0) / self.dt))
            rest = last.speed[k:-1] if 0 < k < n else np.zeros(0)
            if rest.size:
                out = np.concatenate([rest, np.full(n - rest.size, rest[-1])])
                out[0] = v0
                return out
        out = self.target(t0 + self.dt * np.arange(n))
        out[0] = v0
        return out

    def solve(self, v0: float, d0: float, t0: float, bias_n: float, f_prev: float) -> Plan:
        n, dt, m = self.n, self.dt, self.mass
        vbar = np.maximum(self.nominal(v0, t0), 0.0)
        dbar = d0 + dt * np.concatenate([[0.0], np.cumsum(vbar[:-1])])
        r_bar, dr = (np.asarray(x).ravel() for x in self.lin(vbar, self.ref.slope(dbar)))
        h = dt / m
        a = 1.0 - h * dr
        c = -h * (r_bar - dr * vbar + bias_n)
        p = np.cumprod(a)  # P[k] for k = 1..N
        tmat = np.where(self._tril, np.outer(p, 1.0 / p), 0.0)  # T[k−1, j] = P[k]/P[j+1]
        gamma = h * tmat
        target = self.target(t0 + dt * np.arange(1, n + 1), t0, d0)
        err = p * v0 + tmat @ c - target  # free response minus reference
        q = self.w.speed
        hess = q * (gamma.T @ gamma) + self._dtd
        grad = q * (gamma.T @ err)
        grad[0] -= self._wf * f_prev  # (F[0] − F_prev)² term
        lim = self.phys.limits
        ub = self.phys.drive_force_np(vbar)
        lb = np.full(n, -lim.max_brake_force_n)
        try:
            force, self._active = solve_box_qp(hess, grad, lb, ub, self._shift_active())
        except QpFailure as exc:
            self._active = None
            raise SolveFailure(str(exc)) from None
        speed = np.concatenate([[v0], gamma @ force + err + target])
        if not np.all(np.isfinite(speed)):
            raise SolveFailure("tracking QP: non-finite plan")
        self._last = Plan(t0, dt, force, speed)
        return self._last

    def _shift_active(self) -> np.ndarray | None:
        if self._active is None:
            return None
        return np.concatenate([self._active[1:], self._active[-1:]])


class TrackingNlp:
    """The same tracking problem, not linearised, for CasADi's NLP solvers (IPOPT by default, or FATROP):
    the peer the benchmark runs beside the RTI path. Unknowns F[0..N−1] and v[1..N], the dynamics as
    equality constraints with the model's nonlinear resistances, the drive power as F·v ≤ P_max."""

    mode = "track"

    def __init__(self, physics: MpcPhysics, ref: Reference, horizon_s: float, dt: float,
                 weights: TrackingWeights | None = None, solver: str = "ipopt", options: dict | None = None) -> None:
        import casadi as ca

        self.phys, self.ref, self.dt = physics, ref, dt
        self.n = n = max(1, int(round(horizon_s / dt)))
        w = weights or TrackingWeights()
        m = physics.eff_mass
        lim = physics.limits
        f, v = ca.SX.sym("F", n), ca.SX.sym("v", n)
        p = ca.SX.sym("p", 3 + 2 * n)
        v0, bias, f_prev = p[0], p[1], p[2]
        slope, target = p[3 : 3 + n], p[3 + n :]
        vv = ca.vertcat(v0, v)
        resist = physics.resist.map(n)(vv[:-1].T, slope.T).T
        dyn = vv[1:] - vv[:-1] - (dt / m) * (f - resist - bias)
        df = f - ca.vertcat(f_prev, f[:-1])
        cost = w.speed * ca.sumsqr(v - target) + (w.force_change / m**2) * ca.sumsqr(df)
        g = ca.vertcat(dyn, f * vv[:-1])
        self._lbg = np.concatenate([np.zeros(n), np.full(n, -np.inf)])
        self._ubg = np.concatenate([np.zeros(n), np.full(n, lim.max_power_w)])
        self._lbx = np.concatenate([np.full(n, -lim.max_brake_force_n), np.full(n, -1.0)])
        self._ubx = np.concatenate([np.full(n, lim.max_force_n), np.full(n, lim.top_speed_mps + 1.0)])
        opts = {"print_time": False}
        if solver == "ipopt":
            opts.update({"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                         "ipopt.warm_start_init_point": "yes"})
        opts.update(options or {})
        self.solver = ca.nlpsol("track", solver, {"x": ca.vertcat(f, v), "p": p, "f": cost, "g": g}, opts)
        self._x: np.ndarray | None = None
        self._lam: tuple | None = None

    def solve(self, v0: float, d0: float, t0: float, bias_n: float, f_prev: float) -> Plan:
        n, dt = self.n, self.dt
        tk = t0 + dt * np.arange(1, n + 1)
        target = tracked_speed(self.ref, tk, t0, d0)  # as TrackingMpc: the same problem
        slope = self.ref.slope(d0 + self.ref.distance(t0 + dt * np.arange(n)) - self.ref.distance(t0))
        if self._x is None:
            x0 = np.concatenate([np.zeros(n), target])
        else:
            x0 = np.concatenate([self._x[1:n], self._x[n - 1 : n], self._x[n + 1 :], self._x[-1:]])
        args = {"x0": x0, "p": np.concatenate([[v0, bias_n, f_prev], slope, target]), "lbx": self._lbx,
                "ubx": self._ubx, "lbg": self._lbg, "ubg": self._ubg}
        res = self.solver(**args)
        if not self.solver.stats()["success"]:
            self._x = None
            raise SolveFailure(f"tracking NLP: {self.solver.stats()['return_status']}")
        x = np.asarray(res["x"]).ravel()
        self._x = x
        return Plan(t0, dt, x[:n], np.concatenate([[v0], x[n:]]))
