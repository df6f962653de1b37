"""Recorder node: every graph topic into one rosbag2 MCAP bag per ride (logic in bagio.RideRecorder).

Subscriptions are raw (the CDR bytes go into the bag untouched); only biro/motor's speed is read
(biro_ros.rawmsg), for the split of rides at parking. Reliable QoS, deep queues: the graph's publishers use the
default reliable profile. With `discover_topics`, other topics of the node's namespace (or global
ones) that appear, and whose type the typestore knows, are recorded too.

Names: the ride topics are subscribed by relative name (`biro/motor` -> `/biro/motor`, or
`/car2/biro/motor` under `-r __ns:=/car2`) and stored under the resolved name, as `ros2 bag record`
does; /diagnostics stays global.

Faults (issue 13, docs/reliability.md): at start, bags a kill -9 or a power loss cut short are
repaired (bagio.repair_bags) and reported; the files are private (umask 077, bags 0700/0600);
below `min_free_mb` the bag is closed and recording pauses (ERROR on /diagnostics) until
`resume_free_mb` are free; `retention_max_mb` keeps the bags oldest-first below a size when a car
never uploads; a ride topic whose subscription stays silent while its publisher sends (seen once
after a restart: a DDS endpoint that never delivers) is subscribed again.
"""

from __future__ import annotations

import importlib
import os
import struct
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_bringup.bagio import (
    GRAPH_TOPICS,
    RIDE_PREFIX,
    SPEED_TOPIC,
    RecorderConfig,
    RideRecorder,
    cdr_header_stamp_ns,
    repair_bags,
    typestore,
)
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare
from biro_ros.rawmsg import MOTOR_STATE

IGNORED_TOPICS = {"/rosout", "/parameter_events", "/clock"}
SILENT_RESUBSCRIBE_S = 2.0  # a 50 Hz ride topic silent this long while the others flow: subscribe again
WATCHED_TOPICS = ("/biro/motor", "/biro/battery")  # the 50 Hz streams every ride has


def message_class(msgtype: str) -> Any:
    """'pkg/msg/Name' -> the generated rclpy message class."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def relative(topic: str) -> str:
    """The name a graph topic is subscribed by: relative for the ride topics, /diagnostics global."""
    return topic.lstrip("/") if topic.startswith(RIDE_PREFIX) else topic


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        out = declare(self, "output_dir", "rides", "folder for the ride bags (one sub-folder per ride)")
        ns = self.get_namespace().rstrip("/")
        cfg = RecorderConfig(
            output_dir=Path(out),
            park_speed_mps=declare(self, "park_speed_mps", 0.1, "below this speed the car counts as standing",
                                   min_value=0.0, max_value=5.0, on_change=lambda v: self._set("park_speed_mps", v)),
            park_time_s=declare(self, "park_time_s", 120.0, "standing this long closes the ride's bag",
                                min_value=0.0, max_value=86400.0, on_change=lambda v: self._set("park_time_s", v)),
            flush_interval_s=declare(self, "flush_interval_s", 1.0, "chunk/flush period: the most lost on a crash",
                                     min_value=0.0, max_value=60.0, on_change=self._set_flush_interval),
            preroll_s=declare(self, "preroll_s", 10.0, "parked data kept for the start of the next ride",
                              min_value=0.0, max_value=600.0, on_change=lambda v: self._set("preroll_s", v)),
            time_source=declare(self, "time_source", "header", "bag time: header (ride/bus time) or receive",
                                choices=["header", "receive"]),
            min_free_mb=declare(self, "min_free_mb", 50.0, "below this free space, MB, the bag is closed and "
                                "recording pauses", min_value=1.0, max_value=1e6,
                                on_change=lambda v: self._set("min_free_mb", v),
                                check=lambda v: self._free_order(v, None)),
            resume_free_mb=declare(self, "resume_free_mb", 100.0, "recording resumes once this much is free, MB",
                                   min_value=1.0, max_value=1e6, on_change=lambda v: self._set("resume_free_mb", v),
                                   check=lambda v: self._free_order(None, v)),
            retention_max_mb=declare(self, "retention_max_mb", 0.0, "> 0: keep the ride bags below this total, "
                                     "MB, deleting the oldest first (a car that never uploads); 0 = keep all",
                                     min_value=0.0, max_value=1e9, on_change=self._set_retention),
            ride_prefix=f"{ns}{RIDE_PREFIX}",
        )
        if cfg.min_free_mb > cfg.resume_free_mb:
            raise ValueError(f"parameters 'min_free_mb' {cfg.min_free_mb:g} and 'resume_free_mb' "
                             f"{cfg.resume_free_mb:g}: the first must not exceed the second")
        self.ns = ns
        self.discover = declare(self, "discover_topics", True, "also record other topics that appear",
                                on_change=lambda v: setattr(self, "discover", v))
        self.rec = RideRecorder(cfg, log=self.get_logger().info)
        depth = declare(self, "queue_depth", 5000, "subscription queue per topic (a stalled recorder loses "
                        "nothing until it is full)", min_value=10, max_value=100000)
        self.qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.subs: dict[str, Any] = {}  # resolved topic name -> subscription
        self.types: dict[str, str] = {}
        self.last_rx: dict[str, float] = {}  # resolved topic -> monotonic time of its last message
        self.resubscribed = 0
        self.errors = 0
        self.last_error = ""
        for topic, msgtype in GRAPH_TOPICS.items():  # first: what arrives meanwhile waits in the queues
            self._subscribe(relative(topic), msgtype)
        self.speed_topic = self.resolve_topic_name(relative(SPEED_TOPIC))
        self.store = typestore()  # parses the .msg files: ~0.5 s
        self.repairs = []
        if cfg.output_dir.is_dir():
            try:
                self.repairs = repair_bags(cfg.output_dir, cfg.flush_interval_s)
            except Exception as exc:  # a bag beyond repair must not stop the recording of the next
                self._error(f"repairing the bags in {cfg.output_dir} failed ({exc})")
            for r in self.repairs:
                self.get_logger().warning(f"repaired {r}")
        # Wall-clock timers even with use_sim_time: a 20x /clock would otherwise flush (fsync) and
        # query the graph 20x as often, stall the callbacks and overflow the subscription queues.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self.flush_timer = None
        self._set_flush_interval(cfg.flush_interval_s)
        self.discover_timer = None
        self._discover_clock = steady
        declare(self, "discover_period_s", 5.0, "how often the ROS graph is checked for new topics",
                min_value=0.1, max_value=600.0, on_change=self._set_discover_period)
        self._set_discover_period(self.get_parameter("discover_period_s").value)
        self.create_timer(1.0, self._resubscribe_silent, clock=steady)
        self.diagnostics = diag.DiagnosticsPublisher(self, self._statuses, period_s=1.0)

    def _set(self, name: str, value: Any) -> None:
        setattr(self.rec.config, name, value)

    def _free_order(self, min_mb: float | None, resume_mb: float | None) -> str | None:
        """min_free_mb <= resume_free_mb, else a paused recorder would resume straight into a pause."""
        cfg = getattr(getattr(self, "rec", None), "config", None)
        if cfg is None:  # at start-up: the declared values are checked together below
            return None
        lo = cfg.min_free_mb if min_mb is None else min_mb
        hi = cfg.resume_free_mb if resume_mb is None else resume_mb
        return None if lo <= hi else f"min_free_mb {lo:g} must not exceed resume_free_mb {hi:g}"

    def _set_flush_interval(self, seconds: float) -> None:
        """The chunk period from now on: the flush timer is recreated and the open bag notes it (what a crash
        can lose is the last chunk, so the current period)."""
        rec = getattr(self, "rec", None)
        if rec is not None:
            rec.set_flush_interval(seconds)
        if self.flush_timer is not None:
            self.destroy_timer(self.flush_timer)
        self.flush_timer = self.create_timer(max(seconds, 0.05), self._flush, clock=self._steady)

    def _set_retention(self, limit_mb: float) -> None:
        """A new size limit applies at once (the oldest closed bags deleted now), not at the next ride."""
        self.rec.config.retention_max_mb = limit_mb
        try:
            self.rec.enforce_retention()
        except OSError as exc:
            self._error(f"retention failed ({exc})")

    def _set_discover_period(self, period_s: float) -> None:
        if self.discover_timer is not None:
            self.destroy_timer(self.discover_timer)
        self.discover_timer = self.create_timer(period_s, self._discover, clock=self._discover_clock)

    def _subscribe(self, name: str, msgtype: str) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().warning(f"not recording {name}: type {msgtype} unavailable ({exc})")
            return
        topic = self.resolve_topic_name(name)
        sub = self.create_subscription(cls, name, lambda data, t=topic, m=msgtype: self._on_raw(t, m, data),
                                       self.qos, raw=True)
        self.subs[topic] = sub
        self.types[topic] = msgtype
        self.last_rx.setdefault(topic, time.monotonic())

    def _on_raw(self, topic: str, msgtype: str, data: bytes) -> None:
        self.last_rx[topic] = time.monotonic()
        speed = None
        try:
            header = cdr_header_stamp_ns(data, msgtype)
        except struct.error:
            header = None
        cfg = self.rec.config
        if header and cfg.time_source == "header" and topic.startswith(cfg.ride_prefix):
            t_ns = header  # its bag time is its stamp: the node's (sim-time) clock, ~4 % of the CPU, is not read
        else:
            t_ns = self.get_clock().now().nanoseconds
        if topic == self.speed_topic:
            # read at its CDR offset (biro_ros.rawmsg), not deserialized: 50 a second, for one number
            m = MOTOR_STATE.decode(data)
            if m is not None:
                speed = float(m.vehicle_speed_mps)
            else:  # a garbled message is still recorded, just not used for splitting
                self._error(f"{topic}: cannot decode for the speed")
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

    def _own(self, topic: str) -> bool:
        """A topic of this graph: in the node's namespace, or global when the node has none."""
        return not self.ns or topic.startswith(self.ns + "/") or topic == "/diagnostics"

    def _discover(self) -> None:
        if not self.discover:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in IGNORED_TOPICS or len(types) != 1 or not self._own(topic):
                continue
            if types[0] in self.store.types:
                self._subscribe(topic, types[0])
                self.get_logger().info(f"recording discovered topic {topic} [{types[0]}]")

    def _resubscribe_silent(self) -> None:
        """A 50 Hz ride topic silent for SILENT_RESUBSCRIBE_S while another one flows and it has a
        publisher: destroy and create its subscription again (counted, on /diagnostics)."""
        now = time.monotonic()
        ride = [t for t in self.subs if t in {f"{self.ns}{w}" for w in WATCHED_TOPICS}]
        flowing = any(now - self.last_rx.get(t, 0.0) < 1.0 for t in ride)
        if not flowing:
            return
        for topic in ride:
            if now - self.last_rx.get(topic, now) < SILENT_RESUBSCRIBE_S or self.count_publishers(topic) == 0:
                continue
            self.destroy_subscription(self.subs.pop(topic))
            self._subscribe(topic, self.types[topic])
            self.last_rx[topic] = now
            self.resubscribed += 1
            self.get_logger().warning(f"{topic}: no message for {SILENT_RESUBSCRIBE_S:g} s although it has a "
                                      f"publisher and the other topics flow: subscribed again")

    def _statuses(self) -> list:
        cur = self.rec.current
        level = diag.WARN if self.errors or self.repairs or self.resubscribed else diag.OK
        msg = "recording" if cur else "parked / idle"
        if self.rec.disk_full:
            level, msg = diag.ERROR, self.rec.last_problem
        values = {"bag": cur or "", "bags": len(self.rec.bags), "errors": self.errors, "last_error": self.last_error,
                  "disk_full": self.rec.disk_full, "disk_full_events": self.rec.disk_full_events,
                  "not_recorded_disk_full": self.rec.lost_disk_full,
                  "retention_deleted": " ".join(p.name for p in self.rec.deleted[-5:]),
                  "repaired_at_start": "; ".join(str(r) for r in self.repairs), "resubscribed": self.resubscribed,
                  **{f"count {k}": v for k, v in sorted(self.rec.counts.items())}}
        return [diag.status(f"{self.get_name()}: recorder", level, msg, values)]

    def close(self) -> None:
        """Called by run_node before destruction: close the bag (summary + final metadata)."""
        self.rec.close()


def main(argv: list[str] | None = None) -> int:
    os.umask(0o077)  # the rides say where a customer drove: private to the service user (the process only)
    return run_node(RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
