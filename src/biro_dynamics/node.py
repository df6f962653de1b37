"""biro_dynamics: runs the core energy model (biro_core.live.LiveEstimator) on the live signals.

Subscribes biro/motor (MotorState: speed, the sample clock), biro/battery (BatteryState: ROS sign,
current negative when discharging — flipped here to the core's positive-discharging), biro/elevation
(slope, positive uphill, and its std), biro/ambient_temperature (°C), biro/pressure (Pa),
biro/gnss (course), biro/rental (crew mass). Publishes biro/energy (EnergyEstimate) at
`publish_rate_hz` of bus time (so a 20x replay still gives 10 estimates per ride second) and
/diagnostics at 1 Hz (steady clock). The estimate is the offline evaluation's, one half-window (1 s)
late. Topic names are relative (under the node's namespace; /biro/... without one).

Parameters: `profile` and `state_file` are read at start-up (read-only); the rate, the crew mass
default, the save period, the input timeouts and the pairing wait are tunable at runtime (the next
sample uses them).

Every subscription is raw: the fields are read from the CDR bytes (biro_ros.rawmsg), not deserialized.
Inputs are paired by their header stamps, not by arrival order (biro_dynamics.pairing: a motor
sample waits up to `pairing_wait_s` of bus time for the battery data of its instant, then takes
the latest message of every slower topic stamped at or before it; clock jumps), so the live and
the offline numbers agree. Counters are saved to `state_file` and restored at start when sane, so
a restarted node resumes its SOC and energies.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_core.errors import BiroInputError
from biro_core.live import Estimate, LiveEstimator
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.rostime import split_s, stamp_to_s
from biro_dynamics.pairing import GNSS_TIMEOUT_S, PAIRING_WALL_WAIT_S, StampPairing, sample_at
from biro_ros import diagnostics as diag
from biro_ros import rawmsg
from biro_ros.noderunner import run_node
from biro_ros.params import declare

# the inputs the pairing holds: topic, key, how their fields are read from the raw (CDR) bytes
INPUTS = (("biro/battery", "battery", rawmsg.BATTERY_STATE), ("biro/elevation", "elevation", rawmsg.ELEVATION_ESTIMATE),
          ("biro/ambient_temperature", "temperature", rawmsg.TEMPERATURE),
          ("biro/pressure", "pressure", rawmsg.FLUID_PRESSURE), ("biro/gnss", "gnss", rawmsg.GNSS_STATUS))
LAYOUTS = {key: layout for _, key, layout in INPUTS}


class DynamicsNode(Node):
    """Wires topics to the LiveEstimator; no physics here."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("dynamics", **kwargs)
        profile = declare(self, "profile", "biro", "vehicle profile: a bundled name or a YAML path")
        self.rate = declare(self, "publish_rate_hz", 10.0, "rate of biro/energy, per second of bus time",
                            min_value=0.5, max_value=100.0, on_change=lambda v: setattr(self, "rate", v))
        self.rental_seen = False
        crew = declare(self, "crew_mass_kg", -1.0, "crew mass until /biro/rental says; < 0: the profile's",
                       min_value=-1.0, max_value=1000.0, on_change=self._set_crew_default)
        self.state_file = declare(self, "state_file", "", "where SOC and energy counters are saved ('' = nowhere)")
        self.save_period = declare(self, "state_save_period_s", 1.0, "how often the counters are saved",
                                   min_value=0.1, max_value=3600.0, on_change=lambda v: setattr(self, "save_period", v))
        self.timeouts = {
            "battery": declare(self, "battery_timeout_s", 0.5, "battery data older than this is stale",
                               min_value=0.01, max_value=60.0, on_change=lambda v: self._set_timeout("battery", v)),
            "elevation": declare(self, "elevation_timeout_s", 2.0, "slope older than this: flat road assumed",
                                 min_value=0.01, max_value=600.0,
                                 on_change=lambda v: self._set_timeout("elevation", v)),
            "ambient": declare(self, "ambient_timeout_s", 5.0, "temperature/pressure older than this are unused",
                               min_value=0.01, max_value=600.0, on_change=lambda v: self._set_timeout("ambient", v)),
        }
        self.pairing_wait = declare(self, "pairing_wait_s", 1.0, "how long (bus time) a motor sample waits for its "
                                    "battery data before it is used without", min_value=0.0, max_value=10.0,
                                    on_change=lambda v: self.pairing.set_wait(v))
        try:
            self.model = Model(load_profile(profile))
        except BiroInputError as exc:
            raise ValueError(f"parameter 'profile': {exc}") from exc
        self.est = LiveEstimator(self.model, crew_mass_kg=None if crew < 0 else crew)
        self.restore_msg = "waiting for the first sample" if self.state_file else "state not persisted"
        self._restored = not self.state_file
        self.latest: Estimate | None = None
        self.last: dict[str, tuple[float, Any]] = {}  # newest message of each input (for /diagnostics)
        self.pairing = StampPairing({**self._pairing_timeouts(), "gnss": GNSS_TIMEOUT_S}, wait_s=self.pairing_wait,
                                    wall_wait_s=PAIRING_WALL_WAIT_S)
        self._last_pub_t = -math.inf
        self.samples = 0
        self._last_save = time.monotonic()
        self._save_failed = False

        # The estimator's first estimate imports scipy.signal (seconds on a busy machine): import it
        # here, before the subscriptions exist (readiness), not on the first sample with queues filling.
        import scipy.signal  # noqa: F401

        from biro_interfaces.msg import EffectEnergy, EnergyEstimate

        self.EnergyEstimate, self.EffectEnergy = EnergyEstimate, EffectEnergy
        # deep queues: a 20x replay on a busy machine delivers bursts; a dropped sample bends the energy integral
        qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        # raw (serialized) messages: the ~180 a second are read at their CDR offsets (biro_ros.rawmsg), not turned
        # into Python objects, which cost more CPU than the rest of the node's handling (docs/performance.md)
        self.create_subscription(rawmsg.MOTOR_STATE.msg_class(), "biro/motor", self.on_motor_raw, qos, raw=True)
        for topic, key, layout in INPUTS:
            self.create_subscription(layout.msg_class(), topic,
                                     lambda raw, k=key, lay=layout: self.on_input_fields(k, lay.decode(raw)), qos,
                                     raw=True)
        self.create_subscription(rawmsg.RENTAL_INFO.msg_class(), "biro/rental", self.on_rental_raw, qos, raw=True)
        self.pub = self.create_publisher(EnergyEstimate, "biro/energy", qos)
        self.diagnostics = diag.DiagnosticsPublisher(self, self.diagnostic_statuses)

    def _pairing_timeouts(self) -> dict[str, float]:
        return {**self.timeouts, "temperature": self.timeouts["ambient"], "pressure": self.timeouts["ambient"]}

    def _set_timeout(self, key: str, value: float) -> None:
        """A new input timeout: the pairing judges the next sample with it."""
        self.timeouts[key] = value
        self.pairing.timeouts.update(self._pairing_timeouts())

    def _set_crew_default(self, crew_kg: float) -> None:
        """The crew mass used until /biro/rental reports one (< 0: the profile's); a reported one wins."""
        if not self.rental_seen:
            self.est.crew_mass_kg = self.model.profile.vehicle["crew_mass_kg"] if crew_kg < 0 else crew_kg

    @property
    def rejected_stamps(self) -> int:
        """Motor samples refused for a repeated or backwards stamp (reported on /diagnostics)."""
        return self.pairing.rejected

    def on_input(self, key: str, msg: Any) -> None:
        """An input as a message object (in-process callers; the subscriptions take the raw bytes)."""
        self.on_input_fields(key, LAYOUTS[key].from_message(msg))

    def on_input_fields(self, key: str, m: Any) -> None:
        """An input's stamp (`t`) and fields (rawmsg.Layout's namedtuple; None: undecodable, ignored)."""
        if m is None:
            return
        self.last[key] = (m.t, m)
        for t_m, speed in self.pairing.add_input(key, m.t, m):
            self._push(t_m, speed)

    def on_rental_raw(self, raw: bytes) -> None:
        m = rawmsg.RENTAL_INFO.decode(raw)
        if m is not None:
            self.on_rental(m)

    def on_rental(self, msg: Any) -> None:
        if math.isfinite(msg.crew_mass_kg) and 0.0 <= msg.crew_mass_kg <= 1000.0:
            self.rental_seen = True
            self.est.crew_mass_kg = float(msg.crew_mass_kg)

    def on_motor_raw(self, raw: bytes) -> None:
        m = rawmsg.MOTOR_STATE.decode(raw)
        if m is not None:
            self.take_motor(m.t, m.vehicle_speed_mps)

    def on_motor(self, msg: Any) -> None:
        """A MotorState message object (in-process callers; the subscription takes the raw bytes)."""
        self.take_motor(stamp_to_s(msg.header.stamp), msg.vehicle_speed_mps)

    def take_motor(self, t: float, speed: float) -> None:
        """One motor sample: its bus time and speed, the clock of the estimate."""
        speed = float(speed)
        if not math.isfinite(speed):
            return
        res = self.pairing.add_motor(t, max(speed, 0.0))
        if res.clock_jump:  # a new integration window on the new time line; the counters are kept
            counters = self.est.counters
            self.est = LiveEstimator(self.model, crew_mass_kg=self.est.crew_mass_kg)
            self.est.counters = counters
            self._last_pub_t = -math.inf  # publish on the new time line at once, not once it passes the old one
        for t, v in res.ready:
            self._push(t, v)

    def _push(self, t: float, speed: float) -> None:
        s = sample_at(t, speed, self.pairing.inputs_at(t))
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
        # saved only once the counters are sane (a state the restore would reject helps nobody)
        if self.state_file and math.isfinite(self.est.counters.modeled_soc) and \
                time.monotonic() - self._last_save >= self.save_period:
            self._last_save = time.monotonic()
            self._save()

    def _save(self) -> None:
        """Save the counters; a failure is logged once (not at every save period) and retried."""
        try:
            Path(self.state_file).parent.mkdir(parents=True, exist_ok=True)
            self.est.save(self.state_file)
            self._save_failed = False
        except OSError as exc:
            if not self._save_failed:
                self.get_logger().warning(f"cannot save state to {self.state_file}: {exc}")
            self._save_failed = True

    def publish(self) -> None:
        e = self.latest
        if e is None:
            return
        msg = self.EnergyEstimate()
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_s(e.t)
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
        msg.effects = [self.EffectEnergy(name=n, power_w=float(e.effect_power_w.get(n, 0.0)),
                                         energy_j=float(e.effect_energy_j[n])) for n in names]
        # deprecated parallel arrays, kept for one release (EnergyEstimate.msg)
        msg.effect_names = names
        msg.effect_power_w = [x.power_w for x in msg.effects]
        msg.effect_energy_j = [x.energy_j for x in msg.effects]
        self.pub.publish(msg)

    def diagnostic_statuses(self) -> list[Any]:
        e = self.latest
        t_now = e.t if e else None
        statuses = []
        level = diag.OK
        message = "estimating" if e else "waiting for /biro/motor"
        if e is not None and e.over_demand:
            level, message = diag.WARN, "the pack cannot deliver the modeled demand"
        statuses.append(diag.status("dynamics: estimate", level, message, {
            "samples": self.samples, "rejected_stamps": self.rejected_stamps, "state": self.restore_msg,
            "unpaired_samples": self.pairing.unpaired,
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
        return statuses

    def close(self) -> None:
        for t, speed in self.pairing.flush():  # what still waits for battery data is estimated without it
            self._push(t, speed)
        if self.latest is not None:
            self.publish()
        if self.state_file and self.est.counters.modeled_energy_j:
            self._save()


def main(argv: list[str] | None = None) -> int:
    return run_node(DynamicsNode, argv)


if __name__ == "__main__":
    sys.exit(main())
