"""Bag player node: publish a recorded bag's messages through the graph at `rate` x real time.

The CDR bytes from the bag are published as they are (rclpy publishes serialized messages), so
nothing is decoded. /clock carries the bag time, for nodes running with use_sim_time. The node
sets `finished` at the end of the bag, so run_node exits 0 and the launcher stops the graph.
Pacing (`ReplayClock`) is plain Python: message at bag time t goes out at wall time
start + (t - t_first) / rate.

Names: the ride topics (`/biro/...`, or `/<ns>/biro/...` in a bag recorded under a namespace) are
published under their relative name `biro/...`, so the player's namespace (`biro launch
--namespace`) decides where they go; /clock stays global. Its /diagnostics are stamped with the
bag time it has put on /clock (the ride's time line, as the other nodes' sim time), none before.
`rate` and `max_gap_s` are tunable while it plays; the rest is read at start-up.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_bringup.bagio import typestore
from biro_bringup.recorder import message_class
from biro_core.rostime import NS_PER_S, split_ns
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

RIDE_NAMESPACE = "biro/"


def ride_topic_name(topic: str) -> str:
    """The name to publish a recorded topic under: a ride topic relative (`/car2/biro/motor` ->
    `biro/motor`), anything else as recorded."""
    i = topic.find("/" + RIDE_NAMESPACE)
    return topic[i + 1:] if i >= 0 else topic


def same_layout(recorded: Any, ours: Any, msgtype: str) -> bool:
    """True when the bag's definition of `msgtype` has our fields (names, types, order; constants
    and comments may differ), so its raw CDR bytes can be published as our type."""
    if msgtype not in ours.fielddefs or msgtype not in recorded.fielddefs:
        return True  # nothing to compare: message_class decides whether it can be published
    return recorded.fielddefs[msgtype][1] == ours.fielddefs[msgtype][1]


class ReplayClock:
    """Maps bag time (ns) to wall time (monotonic s) for a replay at `rate` x real time."""

    def __init__(self, t_first_ns: int, rate: float, start_wall: float) -> None:
        self.t_first = t_first_ns
        self.rate = rate
        self.start = start_wall

    def wall_at(self, t_ns: int) -> float:
        return self.start + (t_ns - self.t_first) / NS_PER_S / self.rate

    def bag_time(self, wall: float) -> int:
        return self.t_first + int((wall - self.start) * self.rate * NS_PER_S)


class PlayerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_player", **kwargs)
        bag = declare(self, "bag_path", "", "rosbag2 bag (folder) to play")
        self.rate = declare(self, "rate", 1.0, "replay speed, x real time (from now on, when changed)",
                            min_value=1e-3, max_value=1e4, on_change=self._set_rate)
        self.publish_clock = declare(self, "publish_clock", True, "publish bag time on /clock")
        self.start_delay = declare(self, "start_delay_s", 1.0, "wait for subscribers before the first message",
                                   min_value=0.0, max_value=60.0)
        self.max_gap_ns = NS_PER_S * declare(self, "max_gap_s", 300.0, "bag-time gaps longer than this are skipped",
                                             min_value=0.0, max_value=1e9,
                                             on_change=lambda v: setattr(self, "max_gap_ns", NS_PER_S * v))
        self.wait_subs = declare(self, "wait_subscribers_s", 10.0, "then wait up to this for a first subscriber",
                                 min_value=0.0, max_value=600.0)
        self.finished = False
        self.exit_code = 0
        self.sent = 0
        self.replay: ReplayClock | None = None
        self.clock_ns: int | None = None  # the last bag time put on /clock
        if not bag or not Path(bag).exists():
            self.get_logger().error(f"bag_path {bag!r}: no such bag")
            self.finished, self.exit_code = True, 2
            return
        from rosbags.highlevel import AnyReader

        self.reader = AnyReader([Path(bag)], default_typestore=typestore())
        self.reader.open()
        depth = declare(self, "queue_depth", 5000, "publisher queue per topic (reliable, keep last)",
                        min_value=10, max_value=100000)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        skip = set(declare(self, "skip_topics", ["/diagnostics", "/clock"],
                           "recorded topics not to publish (old diagnostics would pose as live ones)"))
        self.pubs: dict[int, Any] = {}
        ours = typestore()
        for conn in self.reader.connections:
            if conn.topic in skip:
                continue
            if not same_layout(self.reader.typestore, ours, conn.msgtype):
                # e.g. /biro/energy of a bag from the release before EffectEnergy: its bytes would be
                # read with today's layout by every subscriber (the graph recomputes it anyway)
                self.get_logger().warning(f"not playing {conn.topic}: recorded with another definition of "
                                          f"{conn.msgtype} (an older release)")
                continue
            try:
                self.pubs[conn.id] = self.create_publisher(message_class(conn.msgtype), ride_topic_name(conn.topic),
                                                           qos)
            except (ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warning(f"not playing {conn.topic}: type {conn.msgtype} unavailable ({exc})")
        from rosgraph_msgs.msg import Clock

        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.publish_clock else None
        self.messages: Iterator = iter(self.reader.messages())
        self.pending: tuple | None = next(self.messages, None)
        self.t_ready = time.monotonic() + self.start_delay
        self.total = self.reader.message_count
        self.get_logger().info(f"playing {bag}: {self.total} messages, {self.reader.duration / NS_PER_S:.1f} s "
                               f"at {self.rate:g}x")
        self.create_timer(0.005, self._tick)
        self.diagnostics = diag.DiagnosticsPublisher(self, self._statuses, stamp=self._diagnostics_stamp)

    def _set_rate(self, rate: float) -> None:
        """A new replay speed from the current bag time on (nothing skipped, nothing repeated)."""
        if self.replay is not None:
            now = time.monotonic()
            self.replay = ReplayClock(self.replay.bag_time(now), rate, now)
        self.rate = rate

    def _tick(self) -> None:
        now = time.monotonic()
        if self.finished or now < self.t_ready:
            return
        if self.replay is None and now < self.t_ready + self.wait_subs and not any(
                p.get_subscription_count() for p in self.pubs.values()):
            return  # nobody listening yet: the graph's nodes are still starting
        if self.pending is None:
            self._end()
            return
        if self.replay is None:
            self.replay = ReplayClock(self.pending[1], self.rate, now)
        sent_clock = False
        while self.pending is not None and self.replay.wall_at(self.pending[1]) <= now:
            conn, t_ns, raw = self.pending
            if self.clock_pub is not None and not sent_clock:
                self._send_clock(t_ns)
                sent_clock = True
            pub = self.pubs.get(conn.id)
            if pub is not None:
                pub.publish(bytes(raw))
                self.sent += 1
            self.pending = next(self.messages, None)
            if self.pending is not None and self.pending[1] - t_ns > self.max_gap_ns:
                # e.g. a bag of two rides: do not wait through the parked hours in between
                self.replay.t_first += self.pending[1] - t_ns - int(self.max_gap_ns)
        if not sent_clock and self.clock_pub is not None:
            self._send_clock(self.replay.bag_time(now))

    def _send_clock(self, t_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = split_ns(t_ns)
        self.clock_pub.publish(msg)
        self.clock_ns = t_ns

    def _end(self) -> None:
        self.get_logger().info(f"end of bag: {self.sent} messages published")
        self.diagnostics.publish()
        self.finished = True

    def _diagnostics_stamp(self) -> Any:
        """The bag time last put on /clock (the ride's time line), None before the first."""
        if self.clock_ns is None:
            return None
        from builtin_interfaces.msg import Time

        sec, nsec = split_ns(self.clock_ns)
        return Time(sec=sec, nanosec=nsec)

    def _statuses(self) -> list[Any]:
        state = "finished" if self.pending is None else "playing"
        return [diag.status(f"{self.get_name()}: bag player", diag.OK, state,
                            {"sent": self.sent, "total": self.total, "rate": float(self.rate)})]

    def close(self) -> None:
        reader = getattr(self, "reader", None)
        if reader is not None:
            reader.close()


def main(argv: list[str] | None = None) -> int:
    return run_node(PlayerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
