"""biro_mpc: the `mpc` node publishes eco-driving advice on /biro/advice (contract §7), thin rclpy glue
over `biro_core.mpc.advisor.Advisor`.

Subscribes biro/motor (MotorState: speed, the bus clock) and biro/battery (BatteryState: SOC as
`percentage`, 0..1); the names are relative, so `biro launch --namespace NS` moves them under /NS.
The distance along the route is the integral of the motor speed over bus time (trapezoid, as the car's
odometer). With a route (parameter `route`, given by `biro launch --route`)
it publishes Advice at `rate_hz` of bus time (so a 10x replay still gives `rate_hz` advices per ride
second); without one it publishes none and says so on /diagnostics. /diagnostics (1 Hz, steady clock):
solve time (median, p99), failures (solver gave no plan within `budget_ms`: the last plan shifted was
published instead), advices skipped because the node ran behind the bus (`catch_up_periods` advice periods and
`catch_up_wall_s` of wall time: a replay faster than the CPU; the last plan shifted, flagged as a fallback, until
it has caught up), no route. The controller's parameters (mode, horizon, band, cost weights) are tunable at
runtime; what the physics and the reference are built from (profile, route, dt) is read-only (docs/mpc.md).
Both subscriptions take raw messages: the motor frame's stamp and speed come from its bytes, the battery message
is decoded only at an advice.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.mpc.advisor import Advisor, BusLag, ReplayRate
from biro_core.mpc.eco import MIN_HORIZON_S
from biro_core.profile import load_profile
from biro_core.rostime import split_s, stamp_to_s
from biro_core.routefile import read_route
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare
from biro_ros.rawmsg import BATTERY_STATE, motor_stamp_speed

MAX_GAP_S = 1.0  # a longer gap in the motor stamps (a clock jump, a pause) is not integrated


class MpcNode(Node):
    """Wires the live speed and SOC to the Advisor; no physics here."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("mpc", **kwargs)
        # read-only: what the physics and the reference are built from (seconds of work: the route's reference
        # within the car's reach); tunable (`ros2 param set`, validated, applied before the next advice): the
        # controller itself (mode, horizon, band, cost weights: rebuilt on the same physics in milliseconds), the
        # advice rate, the solve budget and the catch-up rule
        profile = declare(self, "profile", "biro", "vehicle profile: a bundled name or a YAML path")
        route = declare(self, "route", "", "route file (contract §8); '' = no route, no advice")
        dt = declare(self, "dt_s", 0.2, "control step of the plan, s", min_value=0.05, max_value=1.0)
        self._dt = dt
        mode = declare(self, "mode", "eco", "eco: least energy within the band; track: follow the route's speed",
                       choices=("eco", "track"), check=lambda v: self._horizon_problem(v, None),
                       on_change=lambda v: self._configure(mode=v))
        horizon = declare(self, "horizon_s", 10.0, "prediction horizon, s (the cost grows with it; at least two "
                          f"control steps, and {MIN_HORIZON_S:g} s in eco)", min_value=0.4, max_value=60.0,
                          check=lambda v: self._horizon_problem(None, v),
                          on_change=lambda v: self._configure(horizon_s=v))
        why = self._horizon_problem(mode, horizon)
        if why:
            raise ValueError(f"parameter 'horizon_s': {why}")
        band = declare(self, "band_kmh", 3.0, "eco: allowed deviation from the route's speed, km/h",
                       min_value=0.1, max_value=30.0, on_change=lambda v: self._configure(band_kmh=v))
        accel = declare(self, "accel_weight", 100.0, "eco cost weight of the acceleration, J per (m/s²)² and s "
                        "(higher: gentler advice, less energy saved)", min_value=0.0, max_value=1e5,
                        on_change=lambda v: self._configure(accel_weight=v))
        smooth = declare(self, "force_change_weight", 0.02, "track cost weight of force changes, (m/s²)² against "
                         "(m/s)² of speed error (higher: smoother pedal, looser tracking)", min_value=0.0,
                         max_value=100.0, on_change=lambda v: self._configure(force_change_weight=v))
        self.rate = declare(self, "rate_hz", 5.0, "advice per second of bus time", min_value=0.5, max_value=50.0,
                            on_change=lambda v: setattr(self, "rate", v))
        budget = declare(self, "budget_ms", 100.0, "a solve longer than this is a failure (fallback)",
                         min_value=1.0, max_value=5000.0, on_change=self._set_budget)
        self.catch_up = declare(self, "catch_up_periods", 2.0, "behind the bus by more than this many advice periods "
                                "(a replay faster than the CPU): advise from the last plan shifted, without a solve, "
                                "until caught up; 0 = always solve", min_value=0.0, max_value=100.0,
                                on_change=lambda v: setattr(self, "catch_up", v))
        self.catch_up_wall = declare(self, "catch_up_wall_s", 0.25, "and behind by more than this many seconds of "
                                     "wall time (bus time over the replay's rate): a 10x replay tolerates a slow "
                                     "solve of 0.25 s, not of 40 ms (2 periods of 0.2 s over 10)", min_value=0.0,
                                     max_value=10.0, on_change=lambda v: setattr(self, "catch_up_wall", v))
        self.lag = BusLag()
        self.replay = ReplayRate()
        self.advisor: Advisor | None = None
        self.no_route = "no route: no advice (biro launch --route ROUTE.csv)"
        if route:
            try:
                model = Model(load_profile(profile))
                self.advisor = Advisor(model, read_route(route), mode=mode, horizon_s=horizon, dt=dt,
                                       band_kmh=band, budget_s=budget / 1000.0)
                self.advisor.configure(accel_weight=accel, force_change_weight=smooth)
                self.no_route = ""
            except BiroInputError as exc:
                raise ValueError(f"parameter 'route' or 'profile': {exc}") from exc
        self.distance = 0.0
        self.soc = math.nan
        self._last: tuple[float, float] | None = None
        self._last_pub = -math.inf
        self.published = 0
        self.frames = 0  # motor frames taken
        self.last_reason = ""

        from sensor_msgs.msg import BatteryState

        from biro_interfaces.msg import Advice, MotorState

        self.Advice = Advice
        # deep queue: a 10x replay on a busy machine delivers bursts; a dropped frame is a lost advice instant
        qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        # relative names: under the graph's namespace (biro launch --namespace)
        # raw (serialized) messages: the stamp and speed of every motor frame are read from their bytes, a battery
        # message (50 Hz, for a SOC that changes over minutes) is decoded only when an advice needs it
        self.MotorState, self.BatteryState = MotorState, BatteryState
        self._battery_raw: bytes | None = None
        self.create_subscription(MotorState, "biro/motor", self.on_motor_raw, qos, raw=True)
        self.create_subscription(BatteryState, "biro/battery", self.on_battery_raw, qos, raw=True)
        self.pub = self.create_publisher(Advice, "biro/advice", 10)
        self.diagnostics = diag.DiagnosticsPublisher(self, self.statuses)

    def _horizon_problem(self, mode: str | None, horizon: float | None) -> str | None:
        """Why (mode, horizon) cannot plan, the missing one being the current value; None when they can."""
        if not (self.has_parameter("mode") and self.has_parameter("horizon_s")) and (mode is None or horizon is None):
            return None  # while declaring: checked once both are known
        mode = self.get_parameter("mode").value if mode is None else mode
        horizon = self.get_parameter("horizon_s").value if horizon is None else horizon
        if horizon < 2.0 * self._dt - 1e-9:
            return f"horizon {horizon:g} s is shorter than two control steps ({2.0 * self._dt:g} s)"
        if mode == "eco" and horizon < MIN_HORIZON_S - 1e-9:
            return f"horizon {horizon:g} s is too short for the eco mode (at least {MIN_HORIZON_S:g} s)"
        return None

    def _configure(self, **change: Any) -> None:
        """A tunable controller parameter changed (validated already): the advisor rebuilds before the next
        advice (this runs in the executor's thread, between two motor frames)."""
        if self.advisor is not None:
            self.advisor.configure(**change)

    def _set_budget(self, budget_ms: float) -> None:
        if self.advisor is not None:
            self.advisor.budget_s = budget_ms / 1000.0

    def on_battery_raw(self, raw: bytes) -> None:
        self._battery_raw = raw

    def on_battery(self, msg: Any) -> None:
        if 0.0 <= msg.percentage <= 1.0:
            self.soc = float(msg.percentage)

    def _take_battery(self) -> None:
        """Decode the last battery message, if a new one came (a bad one is ignored: the SOC stays)."""
        raw, self._battery_raw = self._battery_raw, None
        if raw is not None:
            m = BATTERY_STATE.decode(raw)  # its fields at their CDR offsets (biro_ros.rawmsg); None: garbled
            if m is not None:
                self.on_battery(m)

    def on_motor_raw(self, raw: bytes) -> None:
        got = motor_stamp_speed(raw)  # read at its CDR offsets (biro_ros.rawmsg), deserialized only if odd
        if got is not None:
            self.take_motor(*got)

    def on_motor(self, msg: Any) -> None:
        """A MotorState message object (in-process callers; the subscription takes the raw bytes)."""
        self.take_motor(stamp_to_s(msg.header.stamp), float(msg.vehicle_speed_mps))

    def take_motor(self, t: float, speed: float) -> None:
        """One motor frame: its bus time and speed integrate the distance; an advice when one is due."""
        if not (math.isfinite(speed) and math.isfinite(t)):
            return
        speed = max(speed, 0.0)
        self.frames += 1
        if self._last is not None:
            t_prev, v_prev = self._last
            if 0.0 < t - t_prev <= MAX_GAP_S:
                self.distance += 0.5 * (speed + v_prev) * (t - t_prev)
            elif t < t_prev:  # the clock jumped back (a new replay): a new time line, advise at once
                self._last_pub = -math.inf
                self.lag.reset()
        self._last = (t, speed)
        if self.advisor is not None and t >= self._last_pub + 1.0 / self.rate - 1e-6:
            self._last_pub = t
            # the lag of the advice instants only: their least is the floor as well as all frames' would be
            clock = self.get_clock().now().nanoseconds * 1e-9
            behind = self.lag.update(clock, t)
            rate = self.replay.update(time.monotonic(), clock)
            self._take_battery()
            self.publish(t, speed, behind, behind / rate)

    def publish(self, t: float, speed: float, behind_s: float = 0.0, behind_wall_s: float | None = None) -> None:
        """Advise for bus time t; behind_s: how far the node runs behind the bus (bus time), behind_wall_s the same
        in wall time (None: as behind_s, i.e. 1x)."""
        a = None
        wall = behind_s if behind_wall_s is None else behind_wall_s
        if self.catch_up > 0 and behind_s > self.catch_up / self.rate and wall > self.catch_up_wall:
            a = self.advisor.shifted(self.distance, t, f"{behind_s:.1f} s behind the bus: the last plan shifted")
        if a is None:
            a = self.advisor.advise(speed, self.distance, self.soc, now_s=t)
            self.last_reason = a.reason or self.last_reason
        msg = self.Advice()
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_s(t)
        msg.header.frame_id = "base_link"
        msg.mode = self.advisor.mode
        msg.distance_m = self.distance
        msg.reference_speed_mps = a.reference_speed_mps
        msg.advised_speed_mps = a.advised_speed_mps
        msg.advised_accel_mps2 = a.advised_accel_mps2
        msg.horizon_dt_s = a.horizon_dt_s
        msg.horizon_speed_mps = [float(v) for v in a.horizon_speed_mps]
        msg.expected_saving_wh = a.expected_saving_wh
        msg.solve_ms = a.solve_ms
        msg.fallback = a.fallback
        self.pub.publish(msg)
        self.published += 1

    def statuses(self) -> list:
        if self.advisor is None:
            return [diag.status("mpc: advice", diag.WARN, self.no_route)]
        st = self.advisor.stats
        ms = np.asarray(st.solve_ms) if st.solve_ms else np.zeros(1)
        values = {"advices": self.published, "failures": st.failures, "skipped_behind": st.skipped,
                  "solve_ms_median": float(np.median(ms)),
                  "solve_ms_p99": float(np.percentile(ms, 99)), "distance_m": self.distance}
        level = diag.OK if not st.failures else diag.WARN
        text = "advising" if not st.failures else f"{st.failures} failed solves (last: {self.last_reason})"
        if st.skipped:
            level = diag.WARN
            text += f"; {st.skipped} advices without a solve (behind the bus: the last plan shifted)"
        if not self.published:
            level, text = diag.WARN, "route loaded, waiting for /biro/motor"
        return [diag.status("mpc: advice", level, text, values)]


def main(argv: list[str] | None = None) -> int:
    return run_node(MpcNode, argv)


if __name__ == "__main__":
    sys.exit(main())
