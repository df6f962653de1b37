"""Recorder node: every graph topic into one rosbag2 MCAP bag per ride (logic in bagio.RideRecorder).

Subscriptions are raw (the CDR bytes go into the bag untouched); only /biro/motor is decoded, for
the speed that splits rides at parking. Reliable QoS, deep queues: the graph's publishers use the
default reliable profile. With `discover_topics`, other topics that appear (and whose type the
typestore knows) are recorded too.
"""

from __future__ import annotations

import importlib
import struct
import sys
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_bringup.bagio import GRAPH_TOPICS, SPEED_TOPIC, RecorderConfig, RideRecorder, cdr_header_stamp_ns, typestore
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

IGNORED_TOPICS = {"/rosout", "/parameter_events", "/clock"}


def message_class(msgtype: str) -> Any:
    """'pkg/msg/Name' -> the generated rclpy message class."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        out = declare(self, "output_dir", "rides", "folder for the ride bags (one sub-folder per ride)")
        cfg = RecorderConfig(
            output_dir=Path(out),
            park_speed_mps=declare(self, "park_speed_mps", 0.1, "below this speed the car counts as standing",
                                   min_value=0.0, max_value=5.0),
            park_time_s=declare(self, "park_time_s", 120.0, "standing this long closes the ride's bag",
                                min_value=0.0, max_value=86400.0),
            flush_interval_s=declare(self, "flush_interval_s", 1.0, "chunk/flush period: the most lost on a crash",
                                     min_value=0.0, max_value=60.0),
            preroll_s=declare(self, "preroll_s", 10.0, "parked data kept for the start of the next ride",
                              min_value=0.0, max_value=600.0),
            time_source=declare(self, "time_source", "header", "bag time: header (ride/bus time) or receive",
                                choices=["header", "receive"]),
        )
        self.discover = declare(self, "discover_topics", True, "also record other topics that appear")
        discover_period = declare(self, "discover_period_s", 5.0, "how often the ROS graph is checked for new topics",
                                  min_value=0.1, max_value=600.0)
        self.rec = RideRecorder(cfg, log=self.get_logger().info)
        depth = declare(self, "queue_depth", 5000, "subscription queue per topic (a stalled recorder loses "
                        "nothing until it is full)", min_value=10, max_value=100000)
        self.qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.subs: dict[str, Any] = {}
        self.errors = 0
        self.last_error = ""
        for topic, msgtype in GRAPH_TOPICS.items():  # first: what arrives meanwhile waits in the queues
            self._subscribe(topic, msgtype)
        self.store = typestore()  # parses the .msg files: ~0.5 s
        # Wall-clock timers even with use_sim_time: a 20x /clock would otherwise flush (fsync) and
        # query the graph 20x as often, stall the callbacks and overflow the subscription queues.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(max(cfg.flush_interval_s, 0.05), self._flush, clock=steady)
        self.create_timer(discover_period, self._discover, clock=steady)
        self.diag_pub = self.create_publisher(diag_type(), "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().warning(f"not recording {topic}: type {msgtype} unavailable ({exc})")
            return
        self.subs[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic, m=msgtype: self._on_raw(t, m, data), self.qos, raw=True)

    def _on_raw(self, topic: str, msgtype: str, data: bytes) -> None:
        t_ns = self.get_clock().now().nanoseconds
        speed = None
        try:
            header = cdr_header_stamp_ns(data, msgtype)
        except struct.error:
            header = None
        if topic == SPEED_TOPIC:
            try:
                speed = float(self.store.deserialize_cdr(data, msgtype).vehicle_speed_mps)
            except Exception as exc:  # a garbled message is still recorded, just not used for splitting
                self._error(f"{topic}: cannot decode for the speed ({exc})")
        try:
            self.rec.on_message(topic, msgtype, data, t_ns, speed_mps=speed, header_ns=header)
        except Exception as exc:
            self._error(f"{topic}: not written ({exc})")

    def _error(self, text: str) -> None:
        self.errors += 1
        self.last_error = text
        if self.errors <= 10 or self.errors % 100 == 0:
            self.get_logger().error(f"{text} [{self.errors} errors]")

    def _flush(self) -> None:
        try:
            self.rec.flush()
        except Exception as exc:
            self._error(f"flush failed ({exc})")

    def _discover(self) -> None:
        if not self.discover:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in IGNORED_TOPICS or len(types) != 1:
                continue
            if types[0] in self.store.types:
                self._subscribe(topic, types[0])
                self.get_logger().info(f"recording discovered topic {topic} [{types[0]}]")

    def _publish_diagnostics(self) -> None:
        cur = self.rec.current
        level = diag.WARN if self.errors else diag.OK
        msg = "recording" if cur else "parked / idle"
        values = {"bag": cur or "", "bags": len(self.rec.bags), "errors": self.errors, "last_error": self.last_error,
                  **{f"count {k}": v for k, v in sorted(self.rec.counts.items())}}
        self.diag_pub.publish(diag.array(self.get_clock().now().to_msg(),
                                         diag.status(f"{self.get_name()}: recorder", level, msg, values)))

    def close(self) -> None:
        """Called by run_node before destruction: close the bag (summary + final metadata)."""
        self.rec.close()


def diag_type() -> Any:
    from diagnostic_msgs.msg import DiagnosticArray

    return DiagnosticArray


def main(argv: list[str] | None = None) -> int:
    return run_node(RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
