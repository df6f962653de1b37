"""Declare ROS parameters with a description, a range and validation, in one call, and keep them honest.

Parameters come from the YAML files in biro_bringup/config (`--ros-args --params-file F`); a bad
value is refused with a message naming the parameter and the allowed range, so a node never runs
with a silently clamped setting.

Honest at runtime too (`ros2 param set`, i.e. the rcl_interfaces SetParameters service):

- a parameter declared with `on_change=` is *tunable*: a new value is validated (range, choices,
  the optional `check`) in the node's on_set_parameters callback, refused with a reason when bad,
  and once stored, `on_change(value)` applies it (a timer recreated, a field the next message uses);
- every other parameter is declared `read_only` (ParameterDescriptor.read_only): it is read at
  start-up only, and rclpy refuses a change ("Trying to set a read-only parameter"), so no
  parameter reads back a value the node does not use.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

READ_ONLY_NOTE = " (read-only: read at start-up, restart the node to change it)"


@dataclass
class ParamSpec:
    """What `declare` knows of one parameter: its bounds and, when tunable, how to apply a change."""

    name: str
    min_value: float | None = None
    max_value: float | None = None
    choices: tuple[str, ...] | None = None
    on_change: Callable[[Any], None] | None = None
    check: Callable[[Any], str | None] | None = None

    @property
    def tunable(self) -> bool:
        return self.on_change is not None

    def problem(self, node_name: str, value: Any) -> str | None:
        """Why `value` is not acceptable, or None."""
        if self.choices and value not in self.choices:
            return f"parameter '{self.name}' of node {node_name}: {value!r} is not one of {list(self.choices)}"
        if isinstance(value, int | float) and not isinstance(value, bool):
            if value != value or (self.min_value is not None and value < self.min_value) or (
                    self.max_value is not None and value > self.max_value):
                return (f"parameter '{self.name}' of node {node_name}: {value!r} outside "
                        f"[{self.min_value}, {self.max_value}]")
        if self.check is not None:
            why = self.check(value)
            if why:
                return f"parameter '{self.name}' of node {node_name}: {why}"
        return None


# node -> {parameter name -> spec}; weak, so a destroyed node leaves nothing behind
_REGISTRY: weakref.WeakKeyDictionary[Any, dict[str, ParamSpec]] = weakref.WeakKeyDictionary()


def declare(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    min_value: float | None = None,
    max_value: float | None = None,
    choices: Sequence[str] | None = None,
    read_only: bool | None = None,
    on_change: Callable[[Any], None] | None = None,
    check: Callable[[Any], str | None] | None = None,
) -> Any:
    """Declare `name` on `node` and return its value; raise ValueError naming it when invalid.

    `on_change(value)` makes the parameter tunable: it is called after a runtime change passed
    validation (range, `choices`, `check(value)` -> a reason to refuse, or None). Without it the
    parameter is read-only (`read_only` defaults to `on_change is None`; `read_only=True` with an
    `on_change` is a contradiction and raises TypeError).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    if read_only is None:
        read_only = on_change is None
    if read_only and on_change is not None:
        raise TypeError(f"parameter '{name}': read_only=True and an on_change callback contradict each other")
    if not read_only and on_change is None:
        raise TypeError(f"parameter '{name}': a tunable parameter needs on_change= to apply a change "
                        "(else it would read back a value the node does not use)")
    desc = ParameterDescriptor(description=description + (READ_ONLY_NOTE if read_only else ""), read_only=read_only)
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
    spec = ParamSpec(name, min_value, max_value, tuple(choices) if choices else None, on_change, check)
    value = node.declare_parameter(name, default, desc).value
    why = spec.problem(node.get_name(), value)
    if why:
        raise ValueError(why)
    specs = _REGISTRY.get(node)
    if specs is None:
        specs = _REGISTRY[node] = {}
        ref = weakref.ref(node)  # the callbacks must not keep the node alive
        node.add_on_set_parameters_callback(lambda params: _validate(ref(), params))
        node.add_post_set_parameters_callback(lambda params: _apply(ref(), params))
    specs[name] = spec  # after declare_parameter: the post-set callback of the declaration itself is not ours
    return value


def specs(node: Any) -> dict[str, ParamSpec]:
    """The parameters `declare` declared on `node` (name -> spec); tests iterate the tunable ones."""
    return dict(_REGISTRY.get(node, {}))


def tunable(node: Any) -> list[str]:
    """Names of the node's tunable parameters (declared with on_change)."""
    return [n for n, s in specs(node).items() if s.tunable]


def _validate(node: Any, params: Sequence[Any]) -> Any:
    """on_set_parameters: refuse a value outside its range/choices/check, naming it; accept the rest
    (read-only ones never get here: rclpy refuses them first)."""
    from rcl_interfaces.msg import SetParametersResult

    table = _REGISTRY.get(node, {}) if node is not None else {}
    for p in params:
        spec = table.get(p.name)
        if spec is None:
            continue  # not ours (use_sim_time, ...): rclpy's own rules apply
        why = spec.problem(node.get_name(), p.value)
        if why:
            return SetParametersResult(successful=False, reason=why)
    return SetParametersResult(successful=True)


def _apply(node: Any, params: Sequence[Any]) -> None:
    """post_set_parameters: the values are stored; let each tunable parameter take effect."""
    table = _REGISTRY.get(node, {}) if node is not None else {}
    for p in params:
        spec = table.get(p.name)
        if spec is not None and spec.on_change is not None:
            spec.on_change(p.value)
