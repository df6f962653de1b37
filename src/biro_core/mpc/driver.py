"""The MPC as the driver of the virtual car (`biro_core.simulate.simulate(driver=...)`).

Every control step (dt, a whole number of simulation steps) it estimates the force the model
misses from what the car did, asks the controller for a plan within a time budget, and holds the
plan's first force until the next step. When the solve fails or overruns, the fallback acts: the
last plan shifted by the steps since it was made, else the PID driver on the model's own
resistances. It never waits for a solver beyond its budget's check, and never asks the car for more
than the profile's drive and brake limits.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from biro_core.driver import PidDriver, PidGains
from biro_core.mpc.physics import MpcPhysics
from biro_core.mpc.plan import Plan, SolveFailure
from biro_core.mpc.reference import Reference

HOLD_BRAKE = 0.3  # brake pedal that holds a standing car (as the PID)
FINAL_BRAKE_MPS = 0.3  # below this speed, with a stop ahead, the brake pedal goes down fully


class Controller(Protocol):
    mode: str
    dt: float
    n: int

    def solve(self, v0: float, d0: float, t0: float, bias_n: float, f_prev: float) -> Plan: ...


@dataclass
class StepLog:
    """One control step: when, how long, whether the fallback acted, what was advised."""

    t_s: list[float] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    failed: list[bool] = field(default_factory=list)
    advised_speed: list[float] = field(default_factory=list)  # the plan's speed one control step ahead
    force: list[float] = field(default_factory=list)
    bias_n: list[float] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)


class MpcDriver:
    """Drives with a `Controller`; `command` has the PID driver's signature so `simulate` can use it."""

    gains = PidGains()  # `simulate` smooths the target it passes with these (the MPC reads its reference)

    def __init__(self, controller: Controller, physics: MpcPhysics, ref: Reference, sim_dt: float,
                 budget_s: float | None = None, bias_gain: float = 0.5) -> None:
        self.ctl, self.phys, self.ref = controller, physics, ref
        self.sim_dt = sim_dt
        self.every = max(1, int(round(controller.dt / sim_dt)))
        self.budget_s = 0.5 * controller.dt if budget_s is None else budget_s
        self.bias_gain = bias_gain
        self.pid = PidDriver(physics.limits)
        self.log = StepLog()
        self._calls = 0
        self._dist = 0.0
        self._v_prev: float | None = None
        self._plan: Plan | None = None
        self._plan_age = 0
        self._force = 0.0
        self._pred: float | None = None
        self.bias = 0.0

    # the closed loop -------------------------------------------------------------------------------
    def command(self, target_speed: float, target_accel: float, speed: float, resist_n: float,
                eff_mass_kg: float, dt: float) -> tuple[float, float, float]:
        """(accelerator, brake, wheel force) for this simulation step; resist_n and eff_mass_kg are the
        car's truth and are not used: the controller knows only its model."""
        k = self._calls
        self._calls += 1
        if self._v_prev is not None:
            self._dist += 0.5 * (self._v_prev + speed) * dt  # odometry, as the car integrates its speed
        self._v_prev = speed
        if k % self.every == 0:
            self._control(k * dt, speed)
        force = self._force
        lim = self.phys.limits
        if self.ref.standing(k * dt + self.ctl.dt):  # a stop
            if speed <= self.phys.standstill:
                force = -HOLD_BRAKE * lim.max_brake_force_n  # hold the car, as a driver does
            elif speed <= FINAL_BRAKE_MPS:  # the last centimetres firmly, so the car comes to rest rather
                force = -lim.max_brake_force_n  # than roll on below the standstill speed, held but not still
        force = float(np.clip(force, -lim.max_brake_force_n, lim.drive_force_available(speed)))
        if force >= 0.0:
            avail = lim.drive_force_available(speed)
            return (force / avail if avail > 0 else 0.0), 0.0, force
        return 0.0, -force / lim.max_brake_force_n, force

    def _control(self, t: float, speed: float) -> None:
        self._update_bias(speed)
        start = time.perf_counter()
        reason = ""
        try:
            plan = self.ctl.solve(speed, self._dist, t, self.bias, self._force)
            if time.perf_counter() - start > self.budget_s:
                raise SolveFailure(f"over the {1000 * self.budget_s:.0f} ms budget")
        except SolveFailure as exc:
            plan, reason = None, str(exc)
        elapsed = time.perf_counter() - start
        if plan is not None:
            self._plan, self._plan_age = plan, 0
            force = float(plan.force[0])
            advised = float(plan.speed[1])
        else:
            self._plan_age += 1
            old = self._plan.shifted(self._plan_age) if self._plan is not None else None
            if old is not None:
                force, advised = float(old.force[0]), float(old.speed[1])
            else:
                force, advised = self._pid(t, speed), float(self.ref.speed(t + self.ctl.dt))
        self._force = force
        self._pred = speed + self.ctl.dt / self.phys.eff_mass * (
            force - float(self.phys.resist(max(speed, 0.0), float(self.ref.slope(self._dist)))) - self.bias
        )
        log = self.log
        log.t_s.append(t)
        log.step_ms.append(1000.0 * elapsed)
        log.failed.append(plan is None)
        log.reasons.append(reason)
        log.advised_speed.append(advised)
        log.force.append(force)
        log.bias_n.append(self.bias)

    def _update_bias(self, speed: float) -> None:
        """The force the model misses, from the last step's prediction error (offset-free tracking).

        A standing car is held by its brakes: nothing to learn there."""
        if self._pred is None or speed <= self.phys.standstill or self._pred <= self.phys.standstill:
            return
        missed = (self._pred - speed) * self.phys.eff_mass / self.ctl.dt
        self.bias += self.bias_gain * missed

    def _pid(self, t: float, speed: float) -> float:
        ref, dt = self.ref, self.ctl.dt
        target, ahead = float(ref.speed(t)), float(ref.speed(t + dt))
        resist = float(self.phys.resist(max(speed, 0.0), float(ref.slope(self._dist)))) + self.bias
        return self.pid.command(target, (ahead - target) / dt, speed, resist, self.phys.eff_mass, dt)[2]
