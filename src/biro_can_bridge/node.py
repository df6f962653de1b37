"""CAN bridge node: thin rclpy glue over receiver.Receiver and convert.py.

Reads the Biro's buses (SocketCAN live, a replayed candump/asc/blf log, or python-can virtual /
udp_multicast buses for tests) and publishes the graph's topics, stamped with bus time:
/biro/motor, /biro/battery, /biro/pressure, /biro/ambient_temperature, /biro/humidity, /biro/fix,
/biro/gnss, /biro/rental, /diagnostics (1 Hz) and, replaying a log with publish_clock, /clock.
Parameters: config/can_bridge.yaml (every one documented there). It never transmits on a bus.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_can_bridge import convert
from biro_can_bridge.codec import Codec
from biro_can_bridge.receiver import BusSource, LogSource, MultiSource, Receiver, Sample, open_bus
from biro_can_bridge.timeouts import default_timeouts
from biro_core.errors import BiroInputError
from biro_core.rostime import split_s
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

SOURCES = ("socketcan", "log", "virtual", "udp_multicast")


def stamp_msg(t: float) -> Any:
    """Bus time (s) -> builtin_interfaces/Time (clamped at 0: ROS time cannot be negative)."""
    from builtin_interfaces.msg import Time

    sec, nsec = split_s(t)
    return Time(sec=sec, nanosec=nsec)


def build_source(kind: str, channels: list[str], log_path: str, rate: float, backoff_s: float,
                 backoff_max_s: float) -> Any:
    """The receiver's frame source for the `source` parameter (raises ValueError naming the problem)."""
    if kind == "log":
        if not log_path:
            raise ValueError("parameter 'log_path' is empty but source is 'log'")
        try:
            return LogSource(Path(log_path), rate=rate)
        except BiroInputError as exc:
            raise ValueError(f"parameter 'log_path': {exc}") from exc
    if not channels:
        raise ValueError(f"parameter 'channels' is empty but source is {kind!r}")
    interface = {"socketcan": "socketcan", "virtual": "virtual", "udp_multicast": "udp_multicast"}[kind]
    srcs = [
        BusSource(lambda ch=ch: open_bus(interface, ch), name=f"{interface}:{ch}",
                  backoff_s=backoff_s, backoff_max_s=backoff_max_s)
        for ch in channels
    ]
    return srcs[0] if len(srcs) == 1 else MultiSource(srcs)


class CanBridgeNode(Node):
    """Wires the receiver to publishers and timers; all decoding is in the pure modules."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("can_bridge", **kwargs)
        p = self._declare_parameters()
        self.p = p
        try:
            self.codec = Codec(p["dbc_path"] or None)
        except BiroInputError as exc:
            raise ValueError(f"parameter 'dbc_path': {exc}") from exc
        timeouts = default_timeouts(self.codec, factor=p["timeout_factor"], minimum_s=p["timeout_min_s"])
        source = build_source(p["source"], list(p["channels"]), p["log_path"], p["rate"],
                              p["backoff_initial_s"], p["backoff_max_s"])
        self.replay = p["source"] == "log"
        self.rx = Receiver(self.codec, source, timeouts=timeouts)
        self.motor = convert.MotorAssembler(side_timeout_s=1.5 * self.codec.messages["MOTOR_L"].cycle_s,
                                            pedal_timeout_s=timeouts.get("PEDALS", 0.1))
        self.last_gnss_stat: Sample | None = None
        self.finished = False
        self.exit_code = 0
        self._end_at: float | None = None
        self._start_at = time.monotonic() + (p["start_delay_s"] if self.replay else 0.0)
        self._gate_open, self._gate_count, self._gate_since = False, -1, 0.0
        self._last_clock = math.nan
        self.published: dict[str, int] = {}

        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import BatteryState, FluidPressure, NavSatFix, RelativeHumidity, Temperature

        try:
            from biro_interfaces.msg import GnssStatus, MotorState, RentalInfo
        except ImportError as exc:  # the interface package is built by `make setup`
            raise ValueError(f"biro_interfaces is not importable ({exc}): run `make setup`") from exc

        self.types = {"MotorState": MotorState, "GnssStatus": GnssStatus, "RentalInfo": RentalInfo,
                      "BatteryState": BatteryState, "FluidPressure": FluidPressure, "NavSatFix": NavSatFix,
                      "RelativeHumidity": RelativeHumidity, "Temperature": Temperature, "Clock": Clock}
        qos = QoSProfile(depth=p["queue_depth"], reliability=ReliabilityPolicy.RELIABLE)
        self.pub = {
            "motor": self.create_publisher(MotorState, "/biro/motor", qos),
            "battery": self.create_publisher(BatteryState, "/biro/battery", qos),
            "pressure": self.create_publisher(FluidPressure, "/biro/pressure", qos),
            "ambient_temperature": self.create_publisher(Temperature, "/biro/ambient_temperature", qos),
            "humidity": self.create_publisher(RelativeHumidity, "/biro/humidity", qos),
            "fix": self.create_publisher(NavSatFix, "/biro/fix", qos),
            "gnss": self.create_publisher(GnssStatus, "/biro/gnss", qos),
            "rental": self.create_publisher(RentalInfo, "/biro/rental", qos),
        }
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.clock_pub = (self.create_publisher(Clock, "/clock", 10)
                          if self.replay and p["publish_clock"] else None)
        self.create_timer(p["poll_period_s"], self._poll)
        self.create_timer(p["diagnostics_period_s"], self._publish_diagnostics)
        self.get_logger().info(
            f"source={p['source']} channels={list(p['channels'])} log_path={p['log_path'] or '-'} "
            f"rate={p['rate']:g} dbc={self.codec.dbc_path}")

    def _declare_parameters(self) -> dict[str, Any]:
        d = declare
        return {
            "source": d(self, "source", "socketcan", "where frames come from", choices=SOURCES),
            "channels": d(self, "channels", ["can0", "can1"],
                          "bus channels: SocketCAN interfaces, virtual channel names or multicast groups"),
            "log_path": d(self, "log_path", "", "candump .log / .asc / .blf to replay when source is 'log'"),
            "rate": d(self, "rate", 1.0, "replay speed, x real time; 0 = as fast as possible",
                      min_value=0.0, max_value=1000.0),
            "dbc_path": d(self, "dbc_path", "", "DBC file; empty = the bundled biro.dbc"),
            "timeout_factor": d(self, "timeout_factor", 3.0, "a message is stale after this many cycle times",
                                min_value=1.0, max_value=100.0),
            "timeout_min_s": d(self, "timeout_min_s", 0.1, "shortest message timeout, s",
                               min_value=0.01, max_value=60.0),
            "exit_at_end_of_log": d(self, "exit_at_end_of_log", True, "end the process (exit 0) when the log ends"),
            "publish_clock": d(self, "publish_clock", True, "replaying a log: publish /clock from bus time"),
            "start_delay_s": d(self, "start_delay_s", 1.0,
                               "replaying: wait this long for subscribers before the first frame",
                               min_value=0.0, max_value=60.0),
            "end_delay_s": d(self, "end_delay_s", 0.5, "replaying: linger this long after the last frame",
                             min_value=0.0, max_value=60.0),
            "poll_period_s": d(self, "poll_period_s", 0.01, "how often the bus is read, s",
                               min_value=0.001, max_value=0.1),
            "max_frames_per_poll": d(self, "max_frames_per_poll", 2000, "frames read per poll at most",
                                     min_value=1, max_value=100000),
            "diagnostics_period_s": d(self, "diagnostics_period_s", 1.0, "/diagnostics period, s",
                                      min_value=0.1, max_value=60.0),
            "backoff_initial_s": d(self, "backoff_initial_s", 0.1, "first wait before recreating a failed bus, s",
                                   min_value=0.01, max_value=60.0),
            "backoff_max_s": d(self, "backoff_max_s", 5.0, "longest wait between bus re-creations, s",
                               min_value=0.01, max_value=600.0),
            "frame_id": d(self, "frame_id", "base_link", "header frame_id of vehicle messages"),
            "gnss_frame_id": d(self, "gnss_frame_id", "gnss", "header frame_id of /biro/fix and /biro/gnss"),
            "gnss_uere_m": d(self, "gnss_uere_m", 3.0, "GNSS range error for the NavSatFix covariance, m",
                             min_value=0.1, max_value=100.0),
            "battery_design_capacity_ah": d(self, "battery_design_capacity_ah", 111.0,
                                            "pack capacity for BatteryState.design_capacity, Ah",
                                            min_value=1.0, max_value=1000.0),
            "queue_depth": d(self, "queue_depth", 100, "publisher queue depth (reliable)",
                             min_value=1, max_value=10000),
        }

    # ---- timers ---------------------------------------------------------------------------------
    def _replay_may_start(self) -> bool:
        """Replaying: start once /biro/motor has subscribers and their count has held for 1 s (every
        consumer matched: a frame published before its subscriber matches is lost), at most 30 s."""
        if self._gate_open:
            return True
        now = time.monotonic()
        count = self.pub["motor"].get_subscription_count()
        if count != self._gate_count:
            self._gate_count, self._gate_since = count, now
        if (count > 0 and now - self._gate_since >= 1.0) or now - self._start_at > 30.0:
            if count == 0:
                self.get_logger().warning("replay: no subscriber to /biro/motor after 30 s; starting anyway")
            self._gate_open = True
        return self._gate_open

    def _poll(self) -> None:
        if self.finished or time.monotonic() < self._start_at:
            return
        if self.replay and not self._replay_may_start():
            return
        if self._end_at is not None:
            if time.monotonic() >= self._end_at:
                self._publish_diagnostics()
                self.finished = True
            return
        for s in self.rx.poll(max_frames=self.p["max_frames_per_poll"], timeout=0.0):
            self._publish(s)
        for ev in self.rx.take_events():
            if ev.kind in ("bus_error", "clock_jump", "log_issue", "timeout", "bus_restart"):
                self.get_logger().warning(f"{ev.kind}: {ev.reason}")
        if self.clock_pub is not None and math.isfinite(self.rx.last_bus_time) \
                and self.rx.last_bus_time != self._last_clock:
            self._last_clock = self.rx.last_bus_time
            self.clock_pub.publish(self.types["Clock"](clock=stamp_msg(self._last_clock)))
        if self.replay and self.rx.finished:
            self.get_logger().info(f"end of log: {self.rx.frames} frames, {self.rx.samples} decoded, "
                                   f"{self.rx.log_issues} log issue(s)")
            if self.p["exit_at_end_of_log"]:
                self._end_at = time.monotonic() + self.p["end_delay_s"]

    def _header(self, msg: Any, t: float, frame: str) -> Any:
        msg.header.stamp = stamp_msg(t)
        msg.header.frame_id = frame
        return msg

    def _send(self, topic: str, msg: Any) -> None:
        self.pub[topic].publish(msg)
        self.published[topic] = self.published.get(topic, 0) + 1

    def _publish(self, s: Sample) -> None:
        T = self.types
        fid, gfid = self.p["frame_id"], self.p["gnss_frame_id"]
        for t, fields in self.motor.add(s):
            self._send("motor", self._header(T["MotorState"](**fields), t, fid))
        if s.message == "BMS_PACK":
            f = convert.battery_fields(s, self.p["battery_design_capacity_ah"])
            self._send("battery", self._header(T["BatteryState"](**f), s.bus_time, fid))
        elif s.message == "ENV_BME280":
            f = convert.environment_fields(s)
            if math.isfinite(f["pressure_pa"]):
                self._send("pressure", self._header(T["FluidPressure"](fluid_pressure=f["pressure_pa"]),
                                                    s.bus_time, fid))
            if math.isfinite(f["temperature_c"]):
                self._send("ambient_temperature", self._header(T["Temperature"](temperature=f["temperature_c"]),
                                                               s.bus_time, fid))
            if math.isfinite(f["relative_humidity"]):
                self._send("humidity", self._header(
                    T["RelativeHumidity"](relative_humidity=f["relative_humidity"]), s.bus_time, fid))
        elif s.message == "GNSS_STAT":
            self.last_gnss_stat = s
            self._send("gnss", self._header(T["GnssStatus"](**convert.gnss_status_fields(s)), s.bus_time, gfid))
        elif s.message == "GNSS_POS":
            f = convert.navsatfix_fields(s, self.last_gnss_stat, self.p["gnss_uere_m"])
            msg = T["NavSatFix"](latitude=f["latitude"], longitude=f["longitude"], altitude=f["altitude"],
                                 position_covariance=f["position_covariance"],
                                 position_covariance_type=f["position_covariance_type"])
            msg.status.status = f["status"]
            msg.status.service = f["service"]
            self._send("fix", self._header(msg, s.bus_time, gfid))
        elif s.message == "RENTAL":
            self._send("rental", self._header(T["RentalInfo"](**convert.rental_fields(s)), s.bus_time, fid))

    def _publish_diagnostics(self) -> None:
        name = self.get_name()
        statuses = [diag.status(f"{name}: {n}", level, summary, values, hardware_id="biro_can")
                    for n, level, summary, values in self.rx.diagnostics()]
        self.diag_pub.publish(diag.array(self.get_clock().now().to_msg(), *statuses))

    def close(self) -> None:
        """Called by run_node before destruction: release the buses."""
        if self.rx.source is not None:
            self.rx.source.close()


def main(argv: list[str] | None = None) -> int:
    return run_node(CanBridgeNode, argv)  # a bad parameter: run_node prints one line and exits 2


if __name__ == "__main__":
    sys.exit(main())
