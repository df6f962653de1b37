"""What the packages above the core add to it, found through entry points, never through an import.

`biro_core` is the bottom layer and imports no other `biro_*` package (the import contract in
pyproject.toml enforces it). The packages that own a capability the core's commands use declare it
in pyproject.toml's `[project.entry-points."<group>"]`; the core loads it by name at first use:

- `biro.ride_readers`: a `biro_core.readers.RideReader` per ride format (bags: biro_bringup,
  CAN logs: biro_can_bridge); see `biro_core.readers`.
- `biro.can_log_writer`: `write_ride_log(path, columns, meta)` -> frames written (biro_can_bridge),
  for `biro simulate --can`.
- `biro.slope_fusion`: `fuse(columns, dem=None, smooth=True)` -> an object with `slope` (rise/run,
  positive uphill), `sources` and `warnings` (biro_elevation.fusion.fuse_ride); see `biro_core.ride`.

A plugin whose package cannot be imported (a missing optional dependency) is left out and the reason
kept, so that a command can say why a format is unavailable instead of failing with a traceback.
"""

from __future__ import annotations

from functools import cache
from importlib.metadata import entry_points
from typing import Any

READERS_GROUP = "biro.ride_readers"
SLOPE_FUSION_GROUP = "biro.slope_fusion"


@cache
def load_group(group: str) -> tuple[tuple[tuple[str, Any], ...], tuple[str, ...]]:
    """((name, loaded object), ...) of an entry-point group in name order, and why any failed to load."""
    loaded: list[tuple[str, Any]] = []
    failed: list[str] = []
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        if any(name == ep.name for name, _ in loaded):
            continue  # the same distribution seen twice on sys.path
        try:
            loaded.append((ep.name, ep.load()))
        except Exception as exc:  # noqa: BLE001 - any import error of an optional package
            failed.append(f"{ep.name} ({ep.value}): {type(exc).__name__}: {exc}")
    return tuple(loaded), tuple(failed)


def first(group: str) -> Any | None:
    """The first loadable object of `group` (by entry-point name), None when there is none."""
    objs, _failed = load_group(group)
    return objs[0][1] if objs else None
