"""Build diagnostic_msgs/DiagnosticArray messages for /diagnostics (one helper for every node), and
publish them on one clock (`DiagnosticsPublisher`).

One clock for diagnostics: the timer runs on the steady clock (Clock(STEADY_TIME)), so a node
publishes at `period_s` of wall time (1 Hz) whatever the replay rate, while the header stamp is
the node's ROS time (sim time = ride time in a replay, as every other stamp of the graph). A node
on sim time publishes nothing before its first /clock (its ROS time is still 0); a replay source,
which runs on wall time but sets the ride's time, passes `stamp=` (its bus/bag time) instead.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

OK, WARN, ERROR, STALE = 0, 1, 2, 3
TOPIC = "/diagnostics"  # absolute: one /diagnostics for every namespace, as diagnostic_aggregator expects
DEFAULT_PERIOD_S = 1.0


def status(name: str, level: int, message: str, values: Mapping[str, Any] | None = None,
           hardware_id: str = "biro") -> Any:
    """One DiagnosticStatus; `values` are stringified (floats with 6 significant digits)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    kv = [KeyValue(key=str(k), value=(f"{v:.6g}" if isinstance(v, float) else str(v)))
          for k, v in (values or {}).items()]
    return DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id,
                            values=kv)


def array(stamp: Any, *statuses: Any) -> Any:
    """DiagnosticArray with the given header stamp (builtin_interfaces/Time) and statuses."""
    from diagnostic_msgs.msg import DiagnosticArray

    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


def namespace_prefix(node: Any) -> str:
    """'' for a node in '/', 'car2/' for a node in /car2: status names stay apart on the one
    global /diagnostics when two graphs share a domain, and are unchanged without a namespace."""
    ns = node.get_namespace().strip("/")
    return f"{ns}/" if ns else ""


class DiagnosticsPublisher:
    """/diagnostics for one node: a steady-clock timer every `period_s` calls `collect()` (the
    node's DiagnosticStatus list) and publishes them stamped with ROS time.

    `stamp()` (optional) returns the stamp (builtin_interfaces/Time) or None to skip this array
    (a replay source before its first message). Without it the node's clock is used, and a node on
    sim time skips arrays until its first /clock. Status names get the namespace prefix."""

    def __init__(self, node: Any, collect: Callable[[], Iterable[Any]], period_s: float = DEFAULT_PERIOD_S,
                 stamp: Callable[[], Any] | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.collect = collect
        self.stamp = stamp
        self.published = 0
        self.skipped = 0  # arrays not sent: no ride time yet
        self.prefix = namespace_prefix(node)
        self.pub = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self._clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = node.create_timer(period_s, self.publish, clock=self._clock)
        self.period_s = period_s

    def set_period(self, period_s: float) -> None:
        """A new period, from now on (the diagnostics_period_s parameter's on_change)."""
        self.node.destroy_timer(self.timer)
        self.timer = self.node.create_timer(period_s, self.publish, clock=self._clock)
        self.period_s = period_s

    def now_stamp(self) -> Any:
        """The stamp for an array now, or None when there is no time to give it yet."""
        if self.stamp is not None:
            return self.stamp()
        now = self.node.get_clock().now()
        if now.nanoseconds == 0:  # sim time before the first /clock: a 0 stamp would lie
            return None
        return now.to_msg()

    def publish(self) -> bool:
        """Publish one array now (the timer's callback; a node may call it at its end). False if skipped."""
        stamp = self.now_stamp()
        if stamp is None:
            self.skipped += 1
            return False
        statuses = list(self.collect())
        if self.prefix:
            for s in statuses:
                if not s.name.startswith(self.prefix):
                    s.name = self.prefix + s.name
        self.pub.publish(array(stamp, *statuses))
        self.published += 1
        return True
