"""Live eco-driving advice on a route (contract §7-8): the MPC re-anchored to where the car is.

A route file gives speed limits and stop lines along the distance, not a schedule. The reference is
the fastest comfortable speed under the limits that stops at every stop line (`speed_profile_over_
distance`, the paper route's driver), turned into a time trace with a short dwell at each stop. The
live car is slower or faster than that trace, and waits at red lights as long as they last: each
advice re-anchors the reference to the car's distance (the instant the trace reached it), so a plan
always starts from where the car is. The controller is the closed loop's (`EcoMpc` or `TrackingMpc`),
with the same time budget and the last plan shifted as its fallback.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from biro_core.cycles import PAPER_DRIVING, Cycle, speed_profile_over_distance
from biro_core.model import Model
from biro_core.mpc.eco import MIN_HORIZON_S, EcoMpc, EcoSettings
from biro_core.mpc.physics import Conditions, MpcPhysics
from biro_core.mpc.plan import Plan, SolveFailure
from biro_core.mpc.reference import KMH, Reference, reachable
from biro_core.mpc.tracking import TrackingMpc, TrackingWeights
from biro_core.route import Route
from biro_core.routefile import RouteFile

STOP_DWELL_S = 3.0  # how long the reference stands at a stop line
STEP_M = 1.0
# The multiplier's bisection, warm-started from the last advice's: after 10 halvings of its ±60 J/m bracket
# the plan no longer changes (the sample ride's 1000 advices: the same speeds as with the closed loop's 16),
# and each halving is a dynamic programme over the horizon, the largest part of an advice's CPU.
ADVICE_BISECTIONS = 10
# From the warm start the node finds the multiplier by the plans' lower envelope (`eco.plan_speeds`): 21 % less
# CPU per advice than the halving; of the sample ride's 600 first advices 1 moved by more than 0.02 m/s, the
# expected saving the same (658.8 Wh summed), and the demo's closed loop 145.565 Wh against 145.574 Wh
ADVICE_SEARCH = "envelope"


def route_cycle(route: RouteFile, top_speed_mps: float, step_m: float = STEP_M) -> Cycle:
    """The route as a reference trace: speed under its limits (the car's top speed where it has none),
    0 at its ends and stop lines, over time; its elevation (if any) as the road's slope."""
    d_file = route.distance_m
    d = np.arange(0.0, route.length_m + 0.5 * step_m, step_m)
    d[-1] = route.length_m
    limit = route.column("speed_limit_mps")
    cap = np.full(d.size, top_speed_mps)
    if limit is not None:
        ok = np.isfinite(limit)
        cap = np.minimum(cap, np.interp(d, d_file[ok], limit[ok]))
    stop_col = route.column("stop")
    stops = sorted({int(np.argmin(np.abs(d - x))) for x in d_file[np.nan_to_num(stop_col) > 0.5]}) \
        if stop_col is not None else []
    v = speed_profile_over_distance(d, cap, stops, PAPER_DRIVING)
    seg_t = np.diff(d) / np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)
    t = np.concatenate([[0.0], np.cumsum(seg_t)])  # when the trace passes each grid point
    # stand STOP_DWELL_S at each stop line (and at the start): the knots (t, d) gain a flat stretch
    t_knots, d_knots = [0.0], [0.0]
    shift = STOP_DWELL_S
    for i in range(d.size):
        t_knots.append(t[i] + shift)
        d_knots.append(d[i])
        if i in stops:
            shift += STOP_DWELL_S
            t_knots.append(t[i] + shift)
            d_knots.append(d[i])
    t_knots.append(t_knots[-1] + STOP_DWELL_S)
    d_knots.append(d[-1])
    t_s = np.arange(0.0, t_knots[-1] + 1e-9, 0.1)
    dist = np.interp(t_s, t_knots, d_knots)
    speed = np.concatenate([np.diff(dist) / 0.1, [0.0]])  # the trace's own speed: its distance is the route's
    z = route.elevation()
    road = None
    if z is not None:
        zeros = np.zeros(d_file.size)
        road = Route(distance_m=d_file, elevation_m=z, heading_rad=zeros, lat_deg=zeros, lon_deg=zeros,
                     name=route.source)
    return Cycle("route", t_s, speed, road)


@dataclass
class Advice:
    """What the mpc node publishes (SI)."""

    distance_m: float
    reference_speed_mps: float
    advised_speed_mps: float
    advised_accel_mps2: float
    horizon_dt_s: float
    horizon_speed_mps: np.ndarray
    expected_saving_wh: float
    solve_ms: float
    fallback: bool
    reason: str = ""


class BusLag:
    """How far the advice runs behind the bus: the receiving clock minus the sample's bus stamp, above the
    least seen (so a constant offset between the two clocks costs nothing); the least creeps up by DRIFT_PER_S
    per second of bus time, so a slow drift of the two clocks never builds up into a lag."""

    DRIFT_PER_S = 1e-3

    def __init__(self) -> None:
        self.floor = math.inf
        self.last_t = math.nan

    def update(self, clock_s: float, stamp_s: float) -> float:
        """The lag (s) of a sample stamped `stamp_s` received at `clock_s`; 0 while the clock is unset (0)."""
        if clock_s <= 0.0 or not math.isfinite(clock_s):
            return 0.0
        if math.isfinite(self.last_t) and stamp_s > self.last_t:
            self.floor += self.DRIFT_PER_S * (stamp_s - self.last_t)
        self.last_t = stamp_s
        lag = clock_s - stamp_s
        self.floor = min(self.floor, lag)
        return lag - self.floor

    def reset(self) -> None:
        """A new time line (a clock jump back): forget the least lag."""
        self.floor, self.last_t = math.inf, math.nan


class ReplayRate:
    """How fast bus time runs against the steady clock: 1 on the car, 10 in a 10x replay. From the receiving
    clock (the replay's /clock, which stays current while the motor frames queue) at the advice instants, over at
    least WINDOW_S of steady time, so a lag measured in bus time can be read as a lag in wall time."""

    WINDOW_S = 1.0

    def __init__(self) -> None:
        self.rate = 1.0
        self._ref: tuple[float, float] | None = None

    def update(self, steady_s: float, clock_s: float) -> float:
        if clock_s <= 0.0 or not (math.isfinite(clock_s) and math.isfinite(steady_s)):
            return self.rate
        if self._ref is None or clock_s < self._ref[1] or steady_s < self._ref[0]:  # the start, a new time line
            self._ref = (steady_s, clock_s)
        elif steady_s - self._ref[0] >= self.WINDOW_S:
            self.rate = max((clock_s - self._ref[1]) / (steady_s - self._ref[0]), 1e-3)
            self._ref = (steady_s, clock_s)
        return self.rate


@dataclass
class AdvisorStats:
    steps: int = 0
    failures: int = 0
    skipped: int = 0  # advices from the last plan shifted because the node was behind the bus (no solve)
    solve_ms: list[float] = field(default_factory=list)  # wall time of the last 600 advices
    cpu_s: float = 0.0  # CPU time of all advices (of the thread that advises)


class Advisor:
    """The controller on a route, fed the live speed, distance and SOC; no ROS."""

    def __init__(self, model: Model, route: RouteFile, mode: str = "eco", horizon_s: float = 15.0,
                 dt: float = 0.2, band_kmh: float = 3.0, budget_s: float = 0.1, crew_mass_kg: float | None = None,
                 ambient_temp_c: float | None = None) -> None:
        temp = route.ambient_temp_c if ambient_temp_c is None else ambient_temp_c
        self.phys = MpcPhysics(model, Conditions.for_model(model, crew_mass_kg, 15.0 if temp is None else temp))
        self.cycle = route_cycle(route, self.phys.limits.top_speed_mps)
        self.ref = reachable(Reference(self.cycle, band_mps=band_kmh * KMH), self.phys)
        self.mode, self.dt, self.budget_s, self.horizon_s = mode, dt, budget_s, horizon_s
        self.eco = EcoSettings(bisections=ADVICE_BISECTIONS, search=ADVICE_SEARCH)
        self.track = TrackingWeights()
        self._soc0 = route.soc_pct / 100.0 if route.soc_pct is not None else 0.8
        if mode == "eco" and horizon_s < MIN_HORIZON_S - 1e-9:
            raise ValueError(f"horizon_s {horizon_s:g} s is too short for the eco mode (at least {MIN_HORIZON_S:g} s)")
        self.ctl = self._controller()
        self.stats = AdvisorStats()
        self._plan: Plan | None = None
        self._plan_t = 0.0
        self._force = 0.0

    def _controller(self) -> EcoMpc | TrackingMpc:
        if self.mode == "eco":
            return EcoMpc(self.phys, self.ref, self.horizon_s, self.dt, soc=self._soc0, settings=self.eco)
        return TrackingMpc(self.phys, self.ref, self.horizon_s, self.dt, weights=self.track)

    def configure(self, *, mode: str | None = None, horizon_s: float | None = None, band_kmh: float | None = None,
                  accel_weight: float | None = None, force_change_weight: float | None = None) -> None:
        """Change the controller of a running advisor (the node's tunable parameters), between two advices.

        The band only moves the eco bounds (the reference within the car's reach does not depend on it); a
        mode, horizon or weight builds the controller anew on the same physics and reference (a few ms; the
        eco multiplier's warm start starts over). The last plan stays, for the fallback."""
        if band_kmh is not None and not (math.isfinite(band_kmh) and band_kmh > 0.0):
            raise ValueError(f"band_kmh must be > 0, not {band_kmh!r}")
        new_mode = self.mode if mode is None else mode
        new_h = self.horizon_s if horizon_s is None else float(horizon_s)
        if new_mode not in ("eco", "track"):
            raise ValueError(f"mode must be eco or track, not {mode!r}")
        if not (math.isfinite(new_h) and new_h >= 2.0 * self.dt - 1e-9):
            raise ValueError(f"horizon_s must be at least two control steps ({2.0 * self.dt:g} s), not {horizon_s!r}")
        if new_mode == "eco" and new_h < MIN_HORIZON_S - 1e-9:
            raise ValueError(f"horizon_s {new_h:g} s is too short for the eco mode (at least {MIN_HORIZON_S:g} s)")
        for name, value in (("accel_weight", accel_weight), ("force_change_weight", force_change_weight)):
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, not {value!r}")
        # all checked: now change (a refused change leaves the advisor as it was)
        if band_kmh is not None:
            self.ref.band_mps = band_kmh * KMH  # the controllers read it at each solve
        rebuild = new_mode != self.mode or new_h != self.horizon_s
        self.mode, self.horizon_s = new_mode, new_h
        if accel_weight is not None and accel_weight != self.eco.accel_weight:
            self.eco = replace(self.eco, accel_weight=float(accel_weight))
            rebuild = True
        if force_change_weight is not None and force_change_weight != self.track.force_change:
            self.track = replace(self.track, force_change=float(force_change_weight))
            rebuild = True
        if rebuild:
            soc = getattr(self.ctl, "soc", self._soc0)
            self._soc0 = soc
            self.ctl = self._controller()

    @property
    def band_kmh(self) -> float:
        return self.ref.band_mps / KMH

    def reference_time(self, distance_m: float) -> float:
        """The last instant the reference trace was at `distance_m`: where it stood (the start, a stop
        line) the end of its dwell, so a car that waits there (a red light) is advised to go, not to wait
        again."""
        i = int(np.searchsorted(self.ref.d, distance_m + 1e-6, side="right")) - 1
        return float(self.ref.t[min(max(i, 0), self.ref.t.size - 1)])

    def advise(self, speed_mps: float, distance_m: float, soc: float | None = None, now_s: float = 0.0) -> Advice:
        """Advice for the car at `distance_m` along the route at `speed_mps`; `now_s` is bus time (for the
        fallback's shift)."""
        if soc is not None and np.isfinite(soc) and isinstance(self.ctl, EcoMpc):
            self.ctl.soc = float(soc)
        t0 = self.reference_time(distance_m)
        start, cpu0 = time.perf_counter(), time.thread_time()
        reason = ""
        try:
            # tracking closes a distance gap to the reference; here the reference is re-anchored to the car at each
            # advice instead, so the car is where the reference is (t0 is a grid instant: up to 0.4 m apart)
            d0 = distance_m if self.mode == "eco" else float(self.ref.distance(t0))
            plan = self.ctl.solve(max(speed_mps, 0.0), d0, t0, 0.0, self._force)
            if time.perf_counter() - start > self.budget_s:
                raise SolveFailure(f"over the {1000 * self.budget_s:.0f} ms budget")
            self._plan, self._plan_t = plan, now_s
        except SolveFailure as exc:
            reason = str(exc)
            plan = None
        ms = 1000.0 * (time.perf_counter() - start)
        st = self.stats
        st.cpu_s += time.thread_time() - cpu0
        st.steps += 1
        st.failures += plan is None
        st.solve_ms.append(ms)
        del st.solve_ms[:-600]
        if plan is None:
            old = self._plan.shifted(int((now_s - self._plan_t) / self.dt + 1e-6)) if self._plan is not None else None
            if old is None:
                return Advice(distance_m, float(self.ref.speed(t0)), float(self.ref.speed(t0 + self.dt)), 0.0,
                              self.dt, np.zeros(0), 0.0, ms, True, reason)
            plan = old
        self._force = float(plan.force[0])
        return Advice(distance_m, float(self.ref.speed(t0)), float(plan.speed[1]),
                      float((plan.speed[1] - plan.speed[0]) / self.dt), self.dt, plan.speed.copy(),
                      self.expected_saving_wh(plan, distance_m, t0), ms, reason != "", reason)

    def shifted(self, distance_m: float, now_s: float, reason: str) -> Advice | None:
        """The last plan shifted to `now_s` without a solve, flagged as a fallback (the caller is behind the bus
        and catches up); None when there is no plan left to shift."""
        old = self._plan.shifted(int((now_s - self._plan_t) / self.dt + 1e-6)) if self._plan is not None else None
        if old is None:
            return None
        self.stats.skipped += 1
        t0 = self.reference_time(distance_m)
        return Advice(distance_m, float(self.ref.speed(t0)), float(old.speed[1]),
                      float((old.speed[1] - old.speed[0]) / self.dt), self.dt, old.speed.copy(),
                      self.expected_saving_wh(old, distance_m, t0), 0.0, True, reason)

    def expected_saving_wh(self, plan: Plan, distance_m: float, t0: float) -> float:
        """Cell energy of the reference over the plan's horizon minus the plan's (the model prices both)."""
        n = plan.force.size
        tk = t0 + self.dt * np.arange(n + 1)
        ref_v = self.ref.speed(tk)
        ref_v[0] = plan.speed[0]
        v = np.vstack([ref_v, plan.speed])  # both priced in one call of the model (it costs per call, not per point)
        d = distance_m + self.dt * np.cumsum(np.hstack([np.zeros((2, 1)), v[:, :-2]]), axis=1)
        p = self.phys.cell_power_np(v[:, :-1], np.diff(v, axis=1) / self.dt, self.ref.slope(d), 0.8)
        ref_j, plan_j = np.sum(p, axis=1) * self.dt
        return float(ref_j - plan_j) / 3600.0
