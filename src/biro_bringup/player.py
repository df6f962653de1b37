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

Resume (issue 13: a killed replay source must not stop the graph, nor replay the ride twice). With
`resume_file` (the launcher gives a bag replay the run's own file), the player saves a promise before
it publishes: no message with a bag time above P has gone out, P a horizon (`RESUME_HORIZON_S` of
wall time, times the rate, of bag time) ahead of the message in hand; so it saves about twice a
second of wall time. A restarted player whose file belongs to this bag (path, files' sizes and
modification times) skips every message up to P, unpaced, and goes on from there, its /clock
forward only: what the killed one had not published by P is a gap of at most the horizon, never a
duplicate. It waits (at most `wait_subscribers_s`) until its ride topics have subscribers again (it
is a new DDS participant: what it sent before the consumers' readers matched it would reach
nobody). At the end of the bag the file is removed: the next replay starts at the start. The same
rule as the CAN bridge's log replay (biro_can_bridge.resume).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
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
RESUME_HORIZON_S = 0.5  # wall s of promise ahead (x rate of bag time): a resume loses at most this
RESUME_WAIT_TOPICS = ("biro/motor", "biro/battery")  # a resumed player waits for these to have subscribers


@dataclass
class BagResumePoint:
    """The promise: no message with a bag time above `promise_ns` has been published."""

    bag: str  # the bag folder, resolved
    files: str  # its files' names, sizes and modification times: the same bag as it is now
    promise_ns: int
    clock_ns: int  # the last bag time put on /clock: a resumed /clock goes on from here


def bag_identity(bag: str | Path) -> tuple[str, str]:
    """(resolved path, a description of its files) tying a resume point to one bag as it is."""
    path = Path(bag).resolve()
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    return str(path), ";".join(f"{p.name}:{p.stat().st_size}:{p.stat().st_mtime_ns}" for p in files)


def load_resume(path: str | Path, bag: str | Path) -> tuple[BagResumePoint | None, str]:
    """(point, '') when the file holds a promise for this very bag, else (None, why not)."""
    path = Path(path)
    if not path.exists():
        return None, "no resume file"
    try:
        point = BagResumePoint(**json.loads(path.read_text(encoding="utf-8")))
        if not all(isinstance(x, int) for x in (point.promise_ns, point.clock_ns)):
            raise TypeError("times must be integers (ns)")
    except (OSError, ValueError, TypeError) as exc:
        return None, f"resume file {path} unreadable ({exc})"
    try:
        if (point.bag, point.files) != bag_identity(bag):
            return None, f"resume file {path} is for another bag, or the bag changed since"
    except OSError as exc:
        return None, f"the bag {bag} cannot be read ({exc})"
    return point, ""


class BagResumeWriter:
    """Keeps the promise of one replay (pure: no ROS). `before_publish(t_ns, clock_ns)` is called with
    each message's bag time before it goes out and saves a new promise first when it lies beyond the
    last one."""

    def __init__(self, path: str | Path, bag: str | Path, horizon_ns: int) -> None:
        self.path = Path(path)
        self.bag, self.files = bag_identity(bag)
        self.horizon_ns = horizon_ns
        self.promise_ns = -math.inf
        self.saves = 0
        self.error = ""

    def before_publish(self, t_ns: int, clock_ns: int) -> None:
        if t_ns > self.promise_ns:
            self.write(t_ns + self.horizon_ns, clock_ns)

    def write(self, promise_ns: int, clock_ns: int) -> None:
        point = BagResumePoint(self.bag, self.files, int(promise_ns), int(clock_ns))
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text(json.dumps(asdict(point)), encoding="utf-8")
            os.replace(tmp, self.path)  # atomic: a kill mid-write leaves the previous promise
        except OSError as exc:  # the replay goes on; a restart would resume from an older promise
            self.error = f"cannot save {self.path}: {exc}"
            return
        self.error = ""
        self.promise_ns = int(promise_ns)
        self.saves += 1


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
        resume_file = declare(self, "resume_file", "", "where the replay's position is kept, so a restarted "
                              "player resumes it ('' = a restart replays from the start)")
        self.resumer: BagResumeWriter | None = None
        self.resumed_from: BagResumePoint | None = None
        self.finished = False
        self.exit_code = 0
        self.sent = 0
        self.skipped = 0  # resumed: messages up to the killed player's promise, not played again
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
        if resume_file:
            self._resume(resume_file, bag)
        else:
            self.get_logger().info(f"playing {bag}: {self.total} messages, {self.reader.duration / NS_PER_S:.1f} s "
                                   f"at {self.rate:g}x")
        self.create_timer(0.005, self._tick)
        self.diagnostics = diag.DiagnosticsPublisher(self, self._statuses, stamp=self._diagnostics_stamp)

    def _resume(self, resume_file: str, bag: str) -> None:
        """Skip what a killed player may have published (its promise), or start at the start."""
        point, why = load_resume(resume_file, bag)
        skipped = 0
        if point is not None:
            while self.pending is not None and self.pending[1] <= point.promise_ns:
                self.pending = next(self.messages, None)
                skipped += 1
            self.resumed_from = point
            self.clock_ns = point.clock_ns
            self.t_ready = time.monotonic()  # the consumers are up: only their readers must match (below)
            self.get_logger().info(f"resumed the replay of {bag} after bag time {point.promise_ns / NS_PER_S:.3f} "
                                   f"({skipped} messages not played again)")
        else:
            self.get_logger().info(f"playing {bag}: {self.total} messages, {self.reader.duration / NS_PER_S:.1f} s "
                                   f"at {self.rate:g}x ({why}: from the start)")
        self.skipped = skipped
        self.resumer = BagResumeWriter(resume_file, bag, int(RESUME_HORIZON_S * self.rate * NS_PER_S))

    def _listened(self) -> bool:
        """Someone subscribes: a fresh replay waits for any subscriber, a resumed one for the ride topics'."""
        if self.resumed_from is None:
            return any(p.get_subscription_count() for p in self.pubs.values())
        ride = [p for p in self.pubs.values() if p.topic_name.lstrip("/").endswith(RESUME_WAIT_TOPICS)]
        return all(p.get_subscription_count() for p in ride or self.pubs.values())

    def _set_rate(self, rate: float) -> None:
        """A new replay speed from the current bag time on (nothing skipped, nothing repeated)."""
        if self.replay is not None:
            now = time.monotonic()
            self.replay = ReplayClock(self.replay.bag_time(now), rate, now)
        self.rate = rate
        if self.resumer is not None:
            self.resumer.horizon_ns = int(RESUME_HORIZON_S * rate * NS_PER_S)

    def _tick(self) -> None:
        now = time.monotonic()
        if self.finished or now < self.t_ready:
            return
        if self.replay is None and now < self.t_ready + self.wait_subs and not self._listened():
            return  # nobody listening yet: the graph's nodes are still starting (or, resumed, matching again)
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
                if self.resumer is not None:
                    self.resumer.before_publish(t_ns, self.clock_ns if self.clock_ns is not None else t_ns)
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

        if self.clock_ns is not None and t_ns < self.clock_ns:
            t_ns = self.clock_ns  # a resumed /clock goes on from where the killed player's was, never back
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = split_ns(t_ns)
        self.clock_pub.publish(msg)
        self.clock_ns = t_ns

    def _end(self) -> None:
        again = f" ({self.skipped} skipped: played before the restart)" if self.resumed_from is not None else ""
        self.get_logger().info(f"end of bag: {self.sent} messages published{again}")
        if self.resumer is not None:  # played to its end: the next replay of this bag starts at its start
            Path(self.resumer.path).unlink(missing_ok=True)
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
                            {"sent": self.sent, "skipped_on_resume": self.skipped, "total": self.total,
                             "rate": float(self.rate)})]

    def close(self) -> None:
        reader = getattr(self, "reader", None)
        if reader is not None:
            reader.close()


def main(argv: list[str] | None = None) -> int:
    return run_node(PlayerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
