"""biro_dynamics: runs the core energy model (biro_core.live.LiveEstimator) on the live signals.

Subscribes /biro/motor (MotorState: speed, the sample clock), /biro/battery (BatteryState: ROS sign,
current negative when discharging — flipped here to the core's positive-discharging), /biro/elevation
(slope, positive uphill, and its std), /biro/ambient_temperature (°C), /biro/pressure (Pa),
/biro/gnss (course), /biro/rental (crew mass). Publishes /biro/energy (EnergyEstimate) at
`publish_rate_hz` of bus time (so a 20x replay still gives 10 estimates per ride second) and
/diagnostics at 1 Hz. The estimate is the offline evaluation's, one half-window (1 s) late.

Inputs are paired by their header stamps, not by arrival order: a motor sample waits (up to
`pairing_wait_s` of bus time) until the battery data of its instant has arrived, then takes the
latest message of every slower topic stamped at or before it — exactly what `biro export` writes
for the same bag, so the live and the offline numbers agree. Counters are saved to `state_file`
and restored at start when sane, so a restarted node resumes its SOC and energies.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_bringup import diagnostics as diag
from biro_bringup.noderunner import run_node
from biro_bringup.params import declare
from biro_core.errors import BiroInputError
from biro_core.live import Estimate, LiveEstimator, LiveSample
from biro_core.model import Model
from biro_core.profile import load_profile

PAIRING_TOLERANCE_S = 0.01  # half of the 20 ms CAN_Motor cycle


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class DynamicsNode(Node):
    """Wires topics to the LiveEstimator; no physics here."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("dynamics", **kwargs)
        profile = declare(self, "profile", "biro", "vehicle profile: a bundled name or a YAML path")
        self.rate = declare(self, "publish_rate_hz", 10.0, "rate of /biro/energy", min_value=0.5, max_value=100.0)
        crew = declare(self, "crew_mass_kg", -1.0, "crew mass until /biro/rental says; < 0: the profile's",
                       min_value=-1.0, max_value=1000.0)
        self.state_file = declare(self, "state_file", "", "where SOC and energy counters are saved ('' = nowhere)")
        self.save_period = declare(self, "state_save_period_s", 1.0, "how often the counters are saved",
                                   min_value=0.1, max_value=3600.0)
        self.timeouts = {
            "battery": declare(self, "battery_timeout_s", 0.5, "battery data older than this is stale",
                               min_value=0.01, max_value=60.0),
            "elevation": declare(self, "elevation_timeout_s", 2.0, "slope older than this: flat road assumed",
                                 min_value=0.01, max_value=600.0),
            "ambient": declare(self, "ambient_timeout_s", 5.0, "temperature/pressure older than this are unused",
                               min_value=0.01, max_value=600.0),
        }
        self.pairing_wait = declare(self, "pairing_wait_s", 1.0, "how long (bus time) a motor sample waits for its "
                                    "battery data before it is used without", min_value=0.0, max_value=10.0)
        try:
            self.model = Model(load_profile(profile))
        except BiroInputError as exc:
            raise ValueError(f"parameter 'profile': {exc}") from exc
        self.est = LiveEstimator(self.model, crew_mass_kg=None if crew < 0 else crew)
        self.restore_msg = "waiting for the first sample" if self.state_file else "state not persisted"
        self._restored = not self.state_file
        self.latest: Estimate | None = None
        self.last: dict[str, tuple[float, Any]] = {}  # newest message of each input (for /diagnostics)
        self.history: dict[str, deque[tuple[float, Any]]] = {}  # recent messages of each input, by stamp
        self.pending: deque[tuple[float, float]] = deque()  # motor samples (t, speed) waiting for inputs
        self._last_pub_t = -math.inf
        self.rejected_stamps = 0
        self.samples = 0
        self._last_save = time.monotonic()

        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import BatteryState, FluidPressure, Temperature

        from biro_interfaces.msg import ElevationEstimate, EnergyEstimate, GnssStatus, MotorState, RentalInfo

        self.EnergyEstimate = EnergyEstimate
        # deep queues: a 20x replay on a busy machine delivers bursts; a dropped sample bends the energy integral
        qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(MotorState, "/biro/motor", self.on_motor, qos)
        for topic, typ, key in (("/biro/battery", BatteryState, "battery"), ("/biro/elevation", ElevationEstimate,
                                "elevation"), ("/biro/ambient_temperature", Temperature, "temperature"),
                                ("/biro/pressure", FluidPressure, "pressure"), ("/biro/gnss", GnssStatus, "gnss")):
            self.create_subscription(typ, topic, lambda m, k=key: self.on_input(k, m), qos)
        self.create_subscription(RentalInfo, "/biro/rental", self.on_rental, qos)
        self.pub = self.create_publisher(EnergyEstimate, "/biro/energy", qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self.publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_input(self, key: str, msg: Any) -> None:
        t = stamp_s(msg)
        self.last[key] = (t, msg)
        hist = self.history.setdefault(key, deque())
        if hist and t < hist[-1][0]:
            hist.clear()  # the clock went back: the older history belongs to another time line
        hist.append((t, msg))
        keep = 3.0 if key == "battery" else 10.0  # bus seconds: beyond every timeout + pairing wait
        while len(hist) > 2 and hist[1][0] < t - keep:
            hist.popleft()
        if key == "battery":
            self._drain()

    def _at(self, key: str, t: float, timeout: float) -> Any:
        """The latest message of `key` stamped at or before bus time t (within `timeout`), else None."""
        hist = self.history.get(key)
        if not hist:
            return None
        for stamp, msg in reversed(hist):  # queries come in time order: the match is near the end
            if stamp <= t + 1e-9:
                return msg if t - stamp <= timeout else None
        return None

    def on_rental(self, msg: Any) -> None:
        if math.isfinite(msg.crew_mass_kg) and 0.0 <= msg.crew_mass_kg <= 1000.0:
            self.est.crew_mass_kg = float(msg.crew_mass_kg)

    def on_motor(self, msg: Any) -> None:
        t = stamp_s(msg)
        speed = float(msg.vehicle_speed_mps)
        if not math.isfinite(speed):
            return
        if self.pending and t <= self.pending[-1][0] or not self.pending and self.est.buf and t <= self.est.buf[-1].t:
            self.rejected_stamps += 1  # a clock jump backwards or a repeated frame: reported, not used
            newest = self.pending[-1][0] if self.pending else self.est.buf[-1].t
            if t < newest - 5.0:  # a real jump: a new integration window, the counters are kept
                counters = self.est.counters
                self.est = LiveEstimator(self.model, crew_mass_kg=self.est.crew_mass_kg)
                self.est.counters = counters
                self.pending.clear()
                self.history.clear()
            return
        self.pending.append((t, max(speed, 0.0)))
        self._drain()

    def _drain(self) -> None:
        """Estimate the waiting motor samples whose battery data is in (or waited for long enough)."""
        bat_hist = self.history.get("battery")
        newest_bat = bat_hist[-1][0] if bat_hist else -math.inf
        while self.pending:
            t, speed = self.pending[0]
            # the battery frame of the same 20 ms cycle may be stamped a fraction of a millisecond
            # before the motor frame: within half a cycle the latest one at or before t is already in
            if newest_bat < t - PAIRING_TOLERANCE_S and self.pending[-1][0] - t < self.pairing_wait:
                return
            self.pending.popleft()
            self._push(t, speed)

    def _push(self, t: float, speed: float) -> None:
        s = LiveSample(t=t, speed=speed)
        bat = self._at("battery", t, self.timeouts["battery"])
        if bat is not None:
            s.voltage, s.current = float(bat.voltage), -float(bat.current)  # ROS: negative = discharging
            s.soc = float(bat.percentage) if 0.0 <= bat.percentage <= 1.0 else math.nan
        el = self._at("elevation", t, self.timeouts["elevation"])
        if el is not None and math.isfinite(el.slope):
            s.slope, s.slope_std = float(el.slope), float(el.slope_std)
        tmp = self._at("temperature", t, self.timeouts["ambient"])
        if tmp is not None and math.isfinite(tmp.temperature):
            s.ambient_temp_k = float(tmp.temperature) + 273.15
        prs = self._at("pressure", t, self.timeouts["ambient"])
        if prs is not None and math.isfinite(prs.fluid_pressure):
            s.pressure_pa = float(prs.fluid_pressure)
        gn = self._at("gnss", t, 3.0)
        if gn is not None and math.isfinite(gn.course_rad):
            s.heading = float(gn.course_rad)
        if not self._restored:  # restore at the first sample: its bus time tells whether the state is ours
            self._restored = True
            self.restore_msg = self.est.restore(self.state_file, now_t=t)
            self.get_logger().info(self.restore_msg)
        self.samples += 1
        for e in self.est.push(s):
            self.latest = e
            if e.t >= self._last_pub_t + 1.0 / self.rate - 1e-6:
                self._last_pub_t = e.t
                self.publish()
        if self.state_file and time.monotonic() - self._last_save >= self.save_period:
            self._last_save = time.monotonic()
            try:
                Path(self.state_file).parent.mkdir(parents=True, exist_ok=True)
                self.est.save(self.state_file)
            except OSError as exc:
                self.get_logger().warning(f"cannot save state to {self.state_file}: {exc}")

    def publish(self) -> None:
        e = self.latest
        if e is None:
            return
        msg = self.EnergyEstimate()
        msg.header.stamp.sec = int(e.t)
        msg.header.stamp.nanosec = int(round((e.t - int(e.t)) * 1e9)) % 1_000_000_000
        msg.header.frame_id = "base_link"
        msg.speed_mps = e.speed
        msg.distance_m = e.distance_m
        msg.measured_power_w = e.measured_power_w
        msg.modeled_power_w = e.modeled_power_w
        msg.residual_power_w = e.residual_power_w
        msg.measured_energy_j = e.measured_energy_j
        msg.modeled_energy_j = e.modeled_energy_j
        msg.measured_soc = e.measured_soc
        msg.modeled_soc = e.modeled_soc
        msg.over_demand = e.over_demand
        names = list(e.effect_energy_j)
        msg.effect_names = names
        msg.effect_power_w = [e.effect_power_w.get(n, 0.0) for n in names]
        msg.effect_energy_j = [e.effect_energy_j[n] for n in names]
        self.pub.publish(msg)

    def publish_diagnostics(self) -> None:
        e = self.latest
        t_now = e.t if e else None
        statuses = []
        level = diag.OK
        message = "estimating" if e else "waiting for /biro/motor"
        if e is not None and e.over_demand:
            level, message = diag.WARN, "the pack cannot deliver the modeled demand"
        statuses.append(diag.status("dynamics: estimate", level, message, {
            "samples": self.samples, "rejected_stamps": self.rejected_stamps, "state": self.restore_msg,
            "modeled_energy_wh": (e.modeled_energy_j / 3600.0) if e else 0.0,
            "grade_power_std_w": e.grade_power_std_w if e else 0.0}))
        for key, timeout in (("battery", self.timeouts["battery"]), ("elevation", self.timeouts["elevation"]),
                             ("temperature", self.timeouts["ambient"]), ("pressure", self.timeouts["ambient"])):
            item = self.last.get(key)
            if t_now is None:
                continue
            if item is None or abs(t_now - item[0]) > timeout + 1.0:
                what = {"battery": "no battery data: measured power unknown",
                        "elevation": "no slope: flat road assumed",
                        "temperature": "no temperature: cold effects off, default air density",
                        "pressure": "no pressure: default air density"}[key]
                statuses.append(diag.status(f"dynamics: {key} input", diag.WARN if key != "battery" else diag.ERROR,
                                            what))
            else:
                statuses.append(diag.status(f"dynamics: {key} input", diag.OK, "fresh"))
        self.diag_pub.publish(diag.array(self.get_clock().now().to_msg(), *statuses))

    def close(self) -> None:
        while self.pending:  # what is still waiting for battery data is estimated without it
            t, speed = self.pending.popleft()
            self._push(t, speed)
        if self.latest is not None:
            self.publish()
        if self.state_file and self.est.counters.modeled_energy_j:
            try:
                self.est.save(self.state_file)
            except OSError:
                pass


def main(argv: list[str] | None = None) -> int:
    return run_node(DynamicsNode, argv)


if __name__ == "__main__":
    sys.exit(main())
