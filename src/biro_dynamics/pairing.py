"""Pairing the dynamics node's inputs by header stamp, and what a clock jump does to it (no rclpy).

A motor sample (the 50 Hz clock of the estimate) waits, up to `wait_s` of bus time, until the
battery data of its instant has arrived; then it takes the latest message of every input stamped
at or before it, each within its own timeout (older = unknown). That is exactly what `biro export`
writes for the same bag, so the live and the offline numbers agree whatever order the messages
arrive in (DDS delivers topics independently).

Clock jumps, judged from the stamps alone:
- an input stamped before its own newest message: the clock went back; that input's history
  belongs to another time line and is dropped;
- a motor sample not after the newest one (waiting or released): rejected and counted; more than
  `jump_s` back, it is a new time line: the waiting samples and all histories are dropped and the
  caller starts a new integration window (`MotorResult.clock_jump`);
- forward jumps need nothing: inputs older than their timeouts are simply not used.

`sample_at` turns the paired messages into the core's `LiveSample` (SI units, the project's signs).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from biro_core.atmosphere import ZERO_C_K
from biro_core.live import LiveSample
from biro_core.signs import from_battery_state_current

PAIRING_TOLERANCE_S = 0.01  # half of the 20 ms CAN_Motor cycle
TRIGGER = "battery"  # the input a motor sample waits for
KEEP_S = 10.0  # bus seconds of history kept per input: beyond every default timeout
TRIGGER_KEEP_S = 3.0  # the battery arrives at the motor rate: keep less of it
JUMP_S = 5.0  # a motor stamp this far before the newest one is a clock jump, not a late frame
GNSS_TIMEOUT_S = 3.0  # a course older than this is not used
# A motor sample also waits this long in wall time for its battery data: at 10x, 1 s of bus time is 0.1 s
# of wall time, less than the battery topic's delivery can lag behind /biro/motor on a loaded machine (the
# e2e test lost 4 % of the measured energy at load 13). Live (1x) it changes nothing while the BMS talks.
PAIRING_WALL_WAIT_S = 2.0


@dataclass
class MotorResult:
    """What one motor sample caused: the samples now ready, in time order, and what was refused."""

    ready: list[tuple[float, Any]] = field(default_factory=list)
    rejected: bool = False  # a repeated or backwards stamp: not used
    clock_jump: bool = False  # backwards by more than jump_s: the caller starts a new window


class StampPairing:
    """Holds recent messages by stamp and the motor samples waiting for their battery data."""

    def __init__(self, timeouts: dict[str, float], wait_s: float = 1.0,
                 tolerance_s: float = PAIRING_TOLERANCE_S, jump_s: float = JUMP_S, wall_wait_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.wall_wait_s = wall_wait_s  # and at least this long in wall time (0: bus time only)
        self.clock = clock
        self._pending_wall: deque[float] = deque()  # arrival (wall) of each pending sample
        self.unpaired = 0  # samples handed out without their battery data
        self.timeouts = dict(timeouts)
        self.tolerance_s = tolerance_s
        self.jump_s = jump_s
        self.history: dict[str, deque[tuple[float, Any]]] = {}
        self.pending: deque[tuple[float, Any]] = deque()
        self.last_ready_t: float | None = None  # stamp of the newest sample handed out
        self.rejected = 0
        self.set_wait(wait_s)

    def set_wait(self, wait_s: float) -> None:
        """How long a motor sample waits for its battery data (also at runtime: the next sample)."""
        self.wait_s = wait_s
        self._trigger_keep = max(TRIGGER_KEEP_S, wait_s + 2.0 * self.tolerance_s + 1.0)

    # -- inputs ------------------------------------------------------------------------------
    def add_input(self, key: str, t: float, msg: Any) -> list[tuple[float, Any]]:
        """Store an input; returns the motor samples it completes (only the battery does)."""
        hist = self.history.setdefault(key, deque())
        if hist and t < hist[-1][0]:
            hist.clear()  # the clock went back: the older history belongs to another time line
        hist.append((t, msg))
        keep = self._trigger_keep if key == TRIGGER else KEEP_S
        while len(hist) > 2 and hist[1][0] < t - keep:
            hist.popleft()
        return self._drain() if key == TRIGGER else []

    def latest(self, key: str, t: float, timeout: float | None = None) -> Any:
        """The latest message of `key` stamped at or before t, if not older than its timeout; else None."""
        hist = self.history.get(key)
        if not hist:
            return None
        timeout = self.timeouts.get(key, math.inf) if timeout is None else timeout
        for stamp, msg in reversed(hist):  # queries come in time order: the match is near the end
            if stamp <= t + 1e-9:
                return msg if t - stamp <= timeout else None
        return None

    def inputs_at(self, t: float) -> dict[str, Any]:
        """Every input's message for the motor sample at t (None = none fresh enough)."""
        return {key: self.latest(key, t) for key in self.timeouts}

    # -- the motor clock ---------------------------------------------------------------------
    def add_motor(self, t: float, payload: Any) -> MotorResult:
        """A motor sample at bus time t: queued, or refused as a repeat or a clock jump."""
        newest = self.pending[-1][0] if self.pending else self.last_ready_t
        if newest is not None and t <= newest:
            self.rejected += 1
            jump = t < newest - self.jump_s
            if jump:  # a real jump back: a new time line; whatever waits or is held is of the old one
                self.pending.clear()
                self._pending_wall.clear()
                self.history.clear()
                self.last_ready_t = None
            return MotorResult(rejected=True, clock_jump=jump)
        self.pending.append((t, payload))
        self._pending_wall.append(self.clock())
        return MotorResult(ready=self._drain())

    def flush(self) -> list[tuple[float, Any]]:
        """At shutdown: every waiting sample, used with what has arrived."""
        out = list(self.pending)
        self.pending.clear()
        self._pending_wall.clear()
        if out:
            self.last_ready_t = out[-1][0]
        return out

    def _drain(self) -> list[tuple[float, Any]]:
        """The waiting samples whose battery data is in, or that have waited long enough."""
        hist = self.history.get(TRIGGER)
        newest_bat = hist[-1][0] if hist else -math.inf
        out = []
        now = self.clock() if self.wall_wait_s > 0 else 0.0
        while self.pending:
            t, _payload = self.pending[0]
            # the battery frame of the same 20 ms cycle may be stamped a fraction of a millisecond
            # before the motor frame: within half a cycle the latest one at or before t is already in
            missing = newest_bat < t - self.tolerance_s
            if missing and (self.pending[-1][0] - t < self.wait_s
                            or self.wall_wait_s > 0 and now - self._pending_wall[0] < self.wall_wait_s):
                break
            self.unpaired += missing
            out.append(self.pending.popleft())
            self._pending_wall.popleft()
        if out:
            self.last_ready_t = out[-1][0]
        return out


def sample_at(t: float, speed: float, inputs: dict[str, Any]) -> LiveSample:
    """A LiveSample from the paired messages (`sensor_msgs` / `biro_interfaces` fields, duck-typed):
    BatteryState current flipped to positive discharging, temperature °C -> K, a SOC outside
    0..1 (BatteryState's "unknown") -> NaN, non-finite values -> unknown."""
    s = LiveSample(t=t, speed=speed)
    bat = inputs.get("battery")
    if bat is not None:
        s.voltage, s.current = float(bat.voltage), float(from_battery_state_current(bat.current))
        s.soc = float(bat.percentage) if 0.0 <= bat.percentage <= 1.0 else math.nan
    el = inputs.get("elevation")
    if el is not None and math.isfinite(el.slope):
        s.slope, s.slope_std = float(el.slope), float(el.slope_std)
    tmp = inputs.get("temperature")
    if tmp is not None and math.isfinite(tmp.temperature):
        s.ambient_temp_k = float(tmp.temperature) + ZERO_C_K
    prs = inputs.get("pressure")
    if prs is not None and math.isfinite(prs.fluid_pressure):
        s.pressure_pa = float(prs.fluid_pressure)
    gn = inputs.get("gnss")
    if gn is not None and math.isfinite(gn.course_rad):
        s.heading = float(gn.course_rad)
    return s
