"""Per-message timeouts in bus time: which DBC message is fresh, stale or missing (pure)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from biro_can_bridge.codec import Codec


class TimeoutTracker:
    """Per-message staleness in bus time: a message is stale when its last frame is older than
    its timeout, and 'missing' when it never came within the timeout after tracking started."""

    def __init__(self, timeouts: Mapping[str, float]) -> None:
        self.timeouts = dict(timeouts)
        self.last: dict[str, float] = {}
        self.start: float | None = None
        self.state: dict[str, str] = {name: "waiting" for name in self.timeouts}

    def seen(self, name: str, t: float) -> None:
        if self.start is None:
            self.start = t
        if name in self.timeouts:
            self.last[name] = t

    def update(self, now: float) -> list[tuple[str, str, str]]:
        """Re-evaluate every message at bus time `now`; returns the changes
        (name, old_state, new_state), states being ok / stale / missing / waiting."""
        if self.start is None:
            self.start = now
        changes = []
        for name, timeout in self.timeouts.items():
            last = self.last.get(name)
            if last is None:
                new = "missing" if now - self.start > timeout else "waiting"
            else:
                new = "stale" if now - last > timeout else "ok"
            old = self.state.get(name, "waiting")
            if new != old:
                changes.append((name, old, new))
                self.state[name] = new
        return changes

    def age(self, name: str, now: float) -> float:
        last = self.last.get(name)
        return math.inf if last is None else now - last


def default_timeouts(codec: Codec, factor: float = 3.0, minimum_s: float = 0.1) -> dict[str, float]:
    """Timeout per message: `factor` cycle times, at least `minimum_s` (20 ms -> 100 ms)."""
    return {n: max(factor * m.cycle_s, minimum_s) for n, m in codec.messages.items() if m.cycle_s > 0}
