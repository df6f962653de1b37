"""Declare ROS parameters with a description, a range and validation, in one call.

Parameters come from the YAML files in biro_bringup/config (`--ros-args --params-file F`); a bad
value is refused with a message naming the parameter and the allowed range, so a node never runs
with a silently clamped setting.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def declare(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    min_value: float | None = None,
    max_value: float | None = None,
    choices: Sequence[str] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare `name` on `node` and return its value; raise ValueError naming it when invalid."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if min_value is not None or max_value is not None:
        lo = -1e300 if min_value is None else min_value
        hi = 1e300 if max_value is None else max_value
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(max(lo, -(2**62))), to_value=int(min(hi, 2**62)),
                                               step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ValueError(f"parameter '{name}' of node {node.get_name()}: {value!r} is not one of {list(choices)}")
    if isinstance(value, int | float) and not isinstance(value, bool):
        if min_value is not None and value < min_value or max_value is not None and value > max_value:
            raise ValueError(
                f"parameter '{name}' of node {node.get_name()}: {value!r} outside [{min_value}, {max_value}]"
            )
    return value
