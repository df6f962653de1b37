"""ROS time as plain numbers: seconds <-> (sec, nanosec) <-> integer nanoseconds, with no rclpy.

Every node, the recorder, the player and the exporter convert through these, so a stamp written
by one reads back to the same nanosecond in another. `builtin_interfaces/Time` has an unsigned
`sec` and `nanosec` < 1e9: a time that rounds up to the next second carries into `sec`.
"""

from __future__ import annotations

import math
from typing import Any

NS_PER_S = 1_000_000_000


def split_s(t_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds, clamped at 0 (ROS time cannot be negative); NaN -> 0."""
    if not math.isfinite(t_s) or t_s <= 0.0:
        return 0, 0
    return divmod(int(round(t_s * NS_PER_S)), NS_PER_S)


def split_ns(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer nanoseconds, clamped at 0."""
    return divmod(max(0, int(t_ns)), NS_PER_S)


def join_ns(sec: int, nanosec: int) -> int:
    """Integer nanoseconds of (sec, nanosec)."""
    return int(sec) * NS_PER_S + int(nanosec)


def stamp_to_s(stamp: Any) -> float:
    """Seconds of anything with `sec` and `nanosec` (builtin_interfaces/Time, a rosbags message)."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def stamp_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of anything with `sec` and `nanosec`."""
    return join_ns(stamp.sec, stamp.nanosec)
