"""Build diagnostic_msgs/DiagnosticArray messages for /diagnostics (one helper for every node)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

OK, WARN, ERROR, STALE = 0, 1, 2, 3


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
