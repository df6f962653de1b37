"""Eco driving: the least cell energy within ±band of the reference, with its stops and its distance.

The model's power is not smooth: the motors' speed loss appears only while they drive, recuperation
stops at the regen force limit (friction brakes beyond, free in power but wasted in kinetic energy)
and at the SOC gate, and a slow motor cannot recuperate through its own loss. An interior-point
solver on that surface (IPOPT, warm-started, on the same model through the CasADi ops) failed 369 of
976 steps on ECE-15 at a 40 ms median. A dynamic programme does not care: on a grid of speeds inside
the band at each control step, every transition v[k] → v[k+1] is priced by the model itself
(`MpcPhysics.cell_power_np`: `Model.point` + eq. 6 on numpy tables), infeasible ones (beyond the
profile's drive force, drive power or brake force) are excluded, and the distance is kept by a
multiplier λ (J/m) found by bisection, so the plan covers exactly the distance the reference covers:

    min Σ_k [ P_cell(v[k], a[k]) + w·a[k]² ]·dt − λ·Σ_k dt·(v[k] + v[k+1])/2

The horizon ends at the first stop it reaches (there the plan must stand, at the stop's distance)
or at its length (there it must be where the reference is). The same programme over a whole cycle,
stop to stop, is the offline optimum (`offline_optimum`), the limit a closed loop can approach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biro_core.mpc.physics import MpcPhysics
from biro_core.mpc.plan import Plan, SolveFailure
from biro_core.mpc.reference import Reference

ACCEL_MARGIN = 0.98  # of the model's full-drive acceleration, for the reach of the plan
DECEL_REACH = 5.0  # m/s², how fast it can come down to a band it is above
LAM_BRACKET = 60.0  # J/m around the last multiplier
DIST_TOL_M = 0.02  # the distance is kept to this (the stops' 1 m needs far less)
# The plan has no value for the speed it ends with, so over a horizon shorter than this the energy of speeding up
# outweighs any multiplier's reward for the distance: at 0.4 s the car fell 10 m behind the band's lower edge and
# stopped 17.7 m short of a stop (0.8 s: 3.5 m; 1 s: 0.0 m, on the MPC tests' stop-and-go cycle)
MIN_HORIZON_S = 1.0


@dataclass
class EcoSettings:
    """Speed grid points per step, the acceleration penalty (J per (m/s²)² and s), bisection steps."""

    grid: int = 31
    accel_weight: float = 100.0
    bisections: int = 16
    margin_mps: float = 0.15  # the planner keeps this far inside the band: the car is not the model
    search: str = "bisect"  # the multiplier from a warm start: "bisect" (halving) or "envelope" (see plan_speeds)
    lam_range: tuple[float, float] = (-1500.0, 3000.0)  # J/m


def reachable_band(lo: np.ndarray, hi: np.ndarray, v0: float, t: np.ndarray, up: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The band cut to the speeds the car can reach from v0 in time t (full drive: `up`, full brake:
    DECEL_REACH); where the band is out of reach, its reachable edge. This also puts the grid's points
    where the car can go, so the first steps are planned finely."""
    down = np.maximum(0.0, v0 - DECEL_REACH * t)
    up = np.maximum(up, down)
    return np.clip(lo, down, up), np.clip(hi, down, up)


def plan_speeds(phys: MpcPhysics, v0: float, lo: np.ndarray, hi: np.ndarray, slope: np.ndarray, dt: float,
                distance_m: float, soc: float, bias_n: float = 0.0, settings: EcoSettings | None = None,
                lam0: float | None = None) -> tuple[np.ndarray, float]:
    """The least-energy speeds v[0..K] (v[0] = v0) within [lo[k], hi[k]] (k = 1..K) covering `distance_m`
    (as close as the band allows); slope[k] at the K steps; `lam0` a multiplier to start from. Returns
    (speeds, λ)."""
    cfg = settings or EcoSettings()
    k_n = lo.size
    grid = np.linspace(0.0, 1.0, cfg.grid)
    nodes = np.vstack([np.full(cfg.grid, v0), lo[:, None] + (hi - lo)[:, None] * grid[None, :]])  # (K+1, G)
    vc, vn = nodes[:-1, :, None], nodes[1:, None, :]
    accel = (vn - vc) / dt
    m = phys.eff_mass
    power = phys.cell_power_np(vc, accel + bias_n / m, slope[:, None, None], soc)
    force = m * accel + bias_n + phys.resist_np(vc, slope[:, None, None])
    lim = phys.limits
    avail = phys.drive_force_np(nodes[:-1])[:, :, None]
    bad = (force > avail + 1e-6) | (force < -lim.max_brake_force_n)
    cost = np.where(bad, np.inf, (power + cfg.accel_weight * accel**2) * dt)
    # the distance term λ·dt·(v[k] + v[k+1])/2 is separable: its v[k+1] half adds to the value of the next node,
    # its v[k] half to the value of this one (the same for every choice, so it leaves the argmin alone). So no
    # K×G×G table per multiplier: u[k] = value[k] − λ·half[k] carries both halves, one G-vector op per step
    half2 = dt * nodes  # (K+1, G): twice each node's share of a step's distance
    costs = list(cost)  # one view per step, made once for all the multipliers
    rows = np.arange(cfg.grid)

    def path(lam: float) -> tuple[np.ndarray, float, float]:
        """The optimum for multiplier λ: its speeds, its distance D and its cost C (the Lagrangian is C − λ·D)."""
        # one small argmin per step: the per-step Python work is what a solve costs (5 advices a second)
        lam_half2 = lam * half2
        value = -0.5 * lam_half2[k_n]
        choice = np.empty((k_n, cfg.grid), dtype=np.intp)
        for k in range(k_n - 1, -1, -1):
            q = costs[k] + value
            c = q.argmin(axis=1)
            choice[k] = c
            value = q[rows, c] - lam_half2[k]
        if not np.isfinite(value[0]):
            raise SolveFailure("eco plan: no feasible speeds within the band and the car's limits")
        idx = np.empty(k_n + 1, dtype=np.intp)
        idx[0] = 0
        for k in range(k_n):
            idx[k + 1] = choice[k, idx[k]]
        speeds = nodes[np.arange(k_n + 1), idx]
        return (speeds, float(np.sum(0.5 * dt * (speeds[1:] + speeds[:-1]))),
                float(np.sum(cost[np.arange(k_n), idx[:-1], idx[1:]])))

    def plan_at(lam: float) -> tuple[np.ndarray, float, float, float]:
        speeds, dist, c = path(lam)
        return speeds, dist, lam, c

    def envelope(lam0: float) -> tuple[np.ndarray, float]:
        """The multiplier by the plans' own lines: a plan's Lagrangian C − λ·D is a line in λ and the optimum is
        their lower envelope, so the line crossing of the nearest plan short of the distance and the nearest
        beyond it is where a plan between them, if any, must win. Each pass finds a new plan or proves there is
        none: the closer of the two is then the answer the halving would approach. From the last multiplier,
        stepping out (×4) to bracket the distance first."""
        lo_r, hi_r = cfg.lam_range
        first = plan_at(min(max(lam0, lo_r), hi_r))
        if abs(first[1] - distance_m) <= DIST_TOL_M:
            return first[0], first[2]
        short, long_ = (first, None) if first[1] < distance_m else (None, first)
        step = LAM_BRACKET / 8.0
        while short is None or long_ is None:  # bracket the distance
            if long_ is None:
                lam = min(short[2] + step, hi_r)
                got = plan_at(lam)
                if got[1] < distance_m:
                    short = got
                    if lam >= hi_r:
                        return short[0], short[2]  # it cannot go further at any multiplier
                else:
                    long_ = got
            else:
                lam = max(long_[2] - step, lo_r)
                got = plan_at(lam)
                if got[1] > distance_m:
                    long_ = got
                    if lam <= lo_r:
                        return long_[0], long_[2]
                else:
                    short = got
            if abs(got[1] - distance_m) <= DIST_TOL_M:
                return got[0], got[2]
            step *= 4.0
        for _ in range(cfg.bisections):
            if long_[1] - short[1] <= 1e-12:
                break
            lam = (long_[3] - short[3]) / (long_[1] - short[1])  # C_s − λ·D_s = C_l − λ·D_l
            if not short[2] < lam < long_[2]:
                lam = 0.5 * (short[2] + long_[2])
            got = plan_at(lam)
            if abs(got[1] - distance_m) <= DIST_TOL_M:
                return got[0], got[2]
            ref_val = short[3] - lam * short[1]
            if got[3] - lam * got[1] >= ref_val - 1e-9 * max(1.0, abs(ref_val)):
                break  # no plan below the crossing: the two are all there is between them
            if got[1] < distance_m:
                short = got
            else:
                long_ = got
        best = min((short, long_), key=lambda c: abs(c[1] - distance_m))
        return best[0], best[2]

    def bisect(lo_l: float, hi_l: float) -> tuple[tuple[np.ndarray, float, float], bool, bool]:
        """Halve [lo_l, hi_l] towards the distance; the best plan seen, and whether it ever went down / up
        (a side never taken leaves that end of the bracket unproven)."""
        best, down, up = None, False, False
        for _ in range(cfg.bisections):
            lam = 0.5 * (lo_l + hi_l)
            speeds, dist, _ = path(lam)
            if best is None or abs(dist - distance_m) < abs(best[1] - distance_m):
                best = (speeds, dist, lam)
            if abs(dist - distance_m) <= DIST_TOL_M:
                break
            if dist < distance_m:
                lo_l, up = lam, True
            else:
                hi_l, down = lam, True
        return best, down, up

    if lam0 is None:
        best = bisect(*cfg.lam_range)[0]
        return best[0], best[2]
    if cfg.search == "envelope":
        return envelope(lam0)
    # warm start: a bracket around the last step's multiplier. Its ends are checked only when the halving never
    # turned from them (the distance is monotone in λ: a midpoint short of it proves the lower end short too),
    # and a bracket that misses is widened to the full range on that side, as before
    lo_l, hi_l = max(cfg.lam_range[0], lam0 - LAM_BRACKET), min(cfg.lam_range[1], lam0 + LAM_BRACKET)
    best, down, up = bisect(lo_l, hi_l)
    if abs(best[1] - distance_m) > DIST_TOL_M:
        if not up and path(lo_l)[1] > distance_m:
            best = bisect(cfg.lam_range[0], lo_l)[0]
        elif not down and path(hi_l)[1] < distance_m:
            best = bisect(hi_l, cfg.lam_range[1])[0]
    return best[0], best[2]


class EcoMpc:
    """The receding-horizon eco controller: the programme above on the next `horizon_s` each step."""

    mode = "eco"

    def __init__(self, physics: MpcPhysics, ref: Reference, horizon_s: float, dt: float, soc: float = 0.8,
                 settings: EcoSettings | None = None) -> None:
        self.phys, self.ref, self.dt = physics, ref, dt
        self.n = max(2, int(round(horizon_s / dt)))
        self.settings = settings or EcoSettings()
        self.soc = soc
        self._lam: float | None = None
        self._v_tab = np.linspace(0.0, physics.limits.top_speed_mps, 126)
        self._push_tab = physics.drive_force_np(self._v_tab)
        self._v_list = self._v_tab.tolist()
        self._accel_key: tuple[float, float] | None = None
        self._accel: list[float] = []

    def solve(self, v0: float, d0: float, t0: float, bias_n: float, f_prev: float) -> Plan:
        dt, ref = self.dt, self.ref
        tk = t0 + dt * np.arange(1, self.n + 1)
        stand = ref.standing(tk)
        k_n = int(np.argmax(stand)) + 1 if stand.any() else self.n  # end at the first stop in sight
        tk = tk[:k_n]
        lo, hi = ref.band(tk)
        margin = np.minimum(self.settings.margin_mps, 0.5 * (hi - lo))
        up = self._full_drive(v0, bias_n, float(np.max(ref.slope(d0 + ref.distance(tk) - ref.distance(t0)))))
        lo, hi = reachable_band(np.where(lo > 0, lo + margin, lo), np.where(hi > 0, hi - margin, hi), v0, tk - t0,
                                up[: tk.size])
        target = float(ref.distance(tk[-1])) - d0
        d_ref = ref.distance(np.concatenate([[t0], tk[:-1]]))
        slope = ref.slope(d0 + d_ref - d_ref[0])
        try:
            speeds, self._lam = plan_speeds(self.phys, v0, lo, hi, slope, dt, target, self.soc, bias_n,
                                            self.settings, self._lam)
        except SolveFailure:  # the car cannot get back into the band in time (at its power limit, say):
            # plan the best it can from anywhere below the band, as close to the distance as it gets
            lo = np.maximum(0.0, v0 - DECEL_REACH * (tk - t0))
            speeds, self._lam = plan_speeds(self.phys, v0, lo, hi, slope, dt, target, self.soc, bias_n,
                                            self.settings)
        accel = np.diff(speeds) / dt
        force = self.phys.eff_mass * accel + bias_n + self.phys.resist_np(speeds[:-1], slope)
        return Plan(t0, dt, force, speeds)

    def _full_drive(self, v0: float, bias_n: float, slope: float) -> np.ndarray:
        """Speeds at full drive from v0 over the horizon (the model's force and resistance at the steepest
        slope in sight, ACCEL_MARGIN of it): how fast the plan may regain a band it is below."""
        m, dt = self.phys.eff_mass, self.dt
        key = (bias_n, slope)
        if self._accel_key != key:  # the steepest slope in sight changes only where the route's grade does
            accel = ACCEL_MARGIN * (self._push_tab - bias_n - self.phys.resist_np(self._v_tab, slope)) / m
            self._accel_key, self._accel = key, accel.tolist()
        # the Euler steps in plain floats, np.interp's formula on the uniform table: 50 numpy calls cost more
        acc, xs = self._accel, self._v_list
        step, last, top = xs[1] - xs[0], len(xs) - 1, xs[-1]
        v, out = v0, np.empty(self.n)
        for k in range(self.n):
            j = min(max(int(v / step), 0), last - 1)
            if v >= top:
                a = acc[last]
            elif v <= 0.0:
                a = acc[0]
            else:
                a = (acc[j + 1] - acc[j]) / (xs[j + 1] - xs[j]) * (v - xs[j]) + acc[j]
            v = min(v + dt * max(a, 0.0), top)
            out[k] = v
        return out


def offline_optimum(phys: MpcPhysics, ref: Reference, dt: float, soc: float = 0.8,
                    settings: EcoSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The same programme over the whole cycle, stop to stop: (t, v) at the control steps, the limit of
    the closed loop (it knows the whole cycle and the car exactly when `phys` is the car's model)."""
    t = np.arange(0.0, ref.t_end + 1e-9, dt)
    v = np.zeros_like(t)
    stand = ref.standing(t)
    edges = np.flatnonzero(np.diff(stand.astype(int)))
    starts = [i for i in edges if stand[i] and not stand[i + 1]]  # last standing sample before moving
    for i0 in starts:
        nxt = np.flatnonzero(stand[i0 + 1 :])
        i1 = i0 + 1 + (int(nxt[0]) if nxt.size else t.size - i0 - 2)
        tk = t[i0 + 1 : i1 + 1]
        lo, hi = ref.band(tk)
        if not stand[i1]:
            lo[-1] = hi[-1] = float(ref.speed(tk[-1]))
        target = float(ref.distance(tk[-1]) - ref.distance(t[i0]))
        slope = ref.slope(ref.distance(t[i0:i1]))
        speeds, _ = plan_speeds(phys, 0.0, lo, hi, slope, dt, target, soc, 0.0, settings)
        v[i0 : i1 + 1] = speeds
    return t, v
