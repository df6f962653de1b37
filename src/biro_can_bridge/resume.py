"""Where a replay stands, saved so a killed bridge can resume it (pure, no ROS).

A bridge killed during `biro launch --replay LOG` and started again would replay the ride from its
first frame: everything twice in the bag. With a resume file it carries on instead, and the rule that
makes a duplicate impossible is a promise written *before* publishing: the file names a line of the
log and a frame time (`promise_raw`) such that no frame past both has been published. The bridge
saves a new promise, `horizon_s` of bus time ahead of the frames in hand, whenever a frame it is about
to publish lies beyond the last one (so about every horizon_s of bus time: at 1x twice a second). A
restart skips every frame up to the promise: what the killed process had not published by then is a
gap of at most horizon_s of bus time (plus the frames of one read), never a duplicate.

The receiver's clock (its last raw time, the offset of earlier clock jumps, its bus time) is saved
with it, so stamps and /clock go on from where they were, never back.

A file for another log (path, size or modification time differ) is not used: the caller says so. On a
clean end of the log the file is removed: the next replay of the same log starts from its beginning.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

HORIZON_S = 0.5  # bus seconds of promise ahead at 1x (a replay at rate x: x times that, 0.5 s of wall time)
JUMP_TOLERANCE_S = 0.05  # a frame this much before the previous one is a clock jump (as the receiver's)


@dataclass
class ResumePoint:
    """The promise: no frame after `line` with a raw time above `promise_raw` has been published."""

    log_path: str
    log_size: int
    log_mtime_ns: int
    line: int  # frames up to this line of the log were read (and published, or given up)
    promise_raw: float  # raw frame time (the log's clock) up to which frames may have been published
    last_raw: float  # the receiver's clock when it was saved: stamps go on from here
    offset: float
    bus_time: float

    def matches(self, log_path: str | Path) -> str:
        """'' when this point belongs to `log_path` as it is now, else why not."""
        path = Path(log_path)
        try:
            st = path.stat()
        except OSError as exc:
            return f"the log {path} cannot be read ({exc})"
        if str(path.resolve()) != self.log_path:
            return f"it is for another log ({self.log_path})"
        if st.st_size != self.log_size or st.st_mtime_ns != self.log_mtime_ns:
            return f"the log {path} changed since (size or modification time)"
        return ""


def log_identity(log_path: str | Path) -> dict[str, Any]:
    """The fields of ResumePoint that tie it to one log file as it is."""
    path = Path(log_path)
    st = path.stat()
    return {"log_path": str(path.resolve()), "log_size": st.st_size, "log_mtime_ns": st.st_mtime_ns}


def save(path: str | Path, point: ResumePoint) -> None:
    """Write atomically (a kill mid-write leaves the previous file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(asdict(point)), encoding="utf-8")
    os.replace(tmp, path)


def load(path: str | Path) -> tuple[ResumePoint | None, str]:
    """(point, '') or (None, why not: absent, unreadable, implausible)."""
    path = Path(path)
    if not path.exists():
        return None, "no resume file"
    try:
        point = ResumePoint(**json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError) as exc:
        return None, f"resume file {path} unreadable ({exc})"
    numbers = (point.promise_raw, point.last_raw, point.offset, point.bus_time)
    if not isinstance(point.line, int) or point.line < 0 or not all(
            isinstance(x, (int, float)) and math.isfinite(x) for x in numbers):
        return None, f"resume file {path} implausible ({asdict(point)})"
    return point, ""


def remove(path: str | Path) -> None:
    """Forget the point (the log was replayed to its end)."""
    Path(path).unlink(missing_ok=True)


class ResumeWriter:
    """Keeps the promise of one replay: `before_publish` is called with the frame times about to be
    published and saves a new point first when one of them lies beyond the last promise."""

    def __init__(self, path: str | Path, log_path: str | Path, horizon_s: float) -> None:
        self.path = Path(path)
        self.identity = log_identity(log_path)
        self.horizon_s = horizon_s
        self.promise_raw = -math.inf
        self.promise_line = -1
        self.saves = 0
        self.error = ""
        self._prev_raw = -math.inf

    def resumed_at(self, point: ResumePoint) -> None:
        """Continue the promise of the process this one replaces."""
        self.promise_raw, self.promise_line = point.promise_raw, point.line
        self._prev_raw = point.promise_raw

    def before_publish(self, raw_times: list[float], line: int, rx: Any) -> None:
        """`raw_times`: the raw frame times of the samples about to be published, in log order; `line`: the
        last line read; `rx`: the receiver (its clock is saved). Saves first when the promise does not cover
        them: a frame beyond it, or a jump back of the log's clock (a restart skips by time only up to a jump)."""
        times = [t for t in raw_times if math.isfinite(t)]
        if not times:
            return
        jump = False
        prev = self._prev_raw
        for t in times:
            jump = jump or t < prev - JUMP_TOLERANCE_S
            prev = t
        self._prev_raw = prev
        if jump or times[-1] > self.promise_raw:
            self.write(line, times[-1] + self.horizon_s, rx)

    def write(self, line: int, promise_raw: float, rx: Any) -> None:
        """Save a point now (also at a clean stop: the promise is then exactly what was published)."""
        point = ResumePoint(**self.identity, line=int(line), promise_raw=float(promise_raw),
                            last_raw=float(rx.clock_state()[0]), offset=float(rx.clock_state()[1]),
                            bus_time=float(rx.last_bus_time) if math.isfinite(rx.last_bus_time) else 0.0)
        try:
            save(self.path, point)
        except OSError as exc:  # the replay goes on; a restart would then replay from an older point
            self.error = f"cannot save {self.path}: {exc}"
            return
        self.error = ""
        self.promise_raw, self.promise_line = point.promise_raw, point.line
        self.saves += 1
