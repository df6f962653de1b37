"""CAN log files -> frames: candump -L `.log` (also gzipped), `.asc` and `.blf` (python-can).

A bad line is reported as a `LogIssue` (line, what, value, reason) and skipped; the frames around it
are kept, so a damaged log still gives every good frame it holds.
"""

from __future__ import annotations

import gzip
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can

from biro_core.errors import BiroInputError, printable


@dataclass
class LogIssue:
    """A problem at one place of a log: `line` is the 1-based line (text logs) or frame number."""

    line: int
    what: str
    value: str
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.reason} ({self.what} {self.value!r})"


# the common case, a classic data frame: '(1598522400.000600) can0 110#BC07000000' [R|T]
_CANDUMP_FAST = re.compile(r"\((\d+\.\d+)\) (\S+) ([0-9A-Fa-f]{3})#((?:[0-9A-Fa-f]{2}){0,8})(?: [RTrt])?")


def _parse_candump_line(text: str) -> can.Message:
    """One candump -L line, '(ts) channel ID#DATA [R|T]'; ValueError with a reason otherwise."""
    m = _CANDUMP_FAST.fullmatch(text)
    if m is not None:
        data = bytes.fromhex(m.group(4))
        return can.Message(timestamp=float(m.group(1)), arbitration_id=int(m.group(3), 16), is_extended_id=False,
                           dlc=len(data), data=data, channel=m.group(2))
    parts = text.split()
    if len(parts) == 4 and parts[3].upper() in ("R", "T"):
        parts = parts[:3]
    if len(parts) != 3:
        raise ValueError(f"expected '(time) channel ID#DATA', got {len(parts)} fields")
    ts_text, channel, frame = parts
    if not (ts_text.startswith("(") and ts_text.endswith(")")):
        raise ValueError("timestamp is not in parentheses")
    ts = float(ts_text[1:-1])
    if not math.isfinite(ts):
        raise ValueError("timestamp is not finite")
    if "#" not in frame:
        raise ValueError("frame has no '#'")
    id_text, data_text = frame.split("#", 1)
    if not id_text or len(id_text) > 8:
        raise ValueError(f"bad identifier {id_text!r}")
    can_id = int(id_text, 16)
    extended = len(id_text) > 3
    if data_text[:1].upper() == "R":
        return can.Message(timestamp=ts, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended,
                           is_remote_frame=True, channel=channel)
    if data_text.startswith("#"):
        raise ValueError("CAN FD frames are not used on the Biro buses")
    if len(data_text) % 2 or len(data_text) > 16:
        raise ValueError(f"payload of {len(data_text)} hex digits")
    data = bytes.fromhex(data_text)
    if can_id & 0x20000000:  # CAN_ERR_FLAG
        return can.Message(timestamp=ts, is_error_frame=True, channel=channel)
    return can.Message(timestamp=ts, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended,
                       dlc=len(data), data=data, channel=channel)


LOG_SUFFIXES = (".log", ".asc", ".blf")


def log_kind(path: Path) -> str:
    """The log format of a path by its suffix, gzip looked through: '.log' for 'ride.log.gz'."""
    suffixes = [s.lower() for s in path.suffixes]
    return suffixes[-2] if suffixes[-1:] == [".gz"] and len(suffixes) > 1 else (suffixes[-1:] or [""])[0]


class LogFrames:
    """Iterate (line, can.Message) over a candump .log, .asc or .blf file.

    A bad candump line is reported in `issues` and skipped (the frames after it still count);
    for .asc/.blf, where python-can parses the file, a parse error ends the file: the frames
    before it are kept and the issue names the frame number where it stopped.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise BiroInputError(f"{self.path}: CAN log not found")
        self.issues: list[LogIssue] = []
        self.kind = log_kind(self.path)
        if self.kind not in LOG_SUFFIXES:
            raise BiroInputError(f"{self.path}: unsupported CAN log type {self.kind!r} (use .log, .asc or .blf)")

    def __iter__(self) -> Iterator[tuple[int, can.Message]]:
        if self.kind == ".log":
            yield from self._candump()
        else:
            yield from self._python_can()

    def _candump(self) -> Iterator[tuple[int, can.Message]]:
        opener = gzip.open if self.path.suffix.lower() == ".gz" else open
        try:
            with opener(self.path, "rt", encoding="ascii", errors="replace") as fh:
                for line_no, line in enumerate(fh, start=1):
                    text = line.strip()
                    if not text or text.startswith("#"):
                        continue
                    try:
                        msg = _parse_candump_line(text)
                    except ValueError as exc:
                        reason = f"unparsable candump line: {printable(exc)}"
                        self.issues.append(LogIssue(line_no, "line", text[:60], reason))
                        continue
                    yield line_no, msg
        except (OSError, EOFError) as exc:  # truncated gzip, unreadable file
            self.issues.append(LogIssue(0, "file", str(self.path), f"read error: {printable(exc)}"))

    def _python_can(self) -> Iterator[tuple[int, can.Message]]:
        count = 0
        try:
            kw = {"relative_timestamp": False} if self.kind == ".asc" else {}
            reader = can.LogReader(str(self.path), **kw)
        except Exception as exc:  # noqa: BLE001 - python-can raises many types for bad headers
            self.issues.append(LogIssue(1, "file", str(self.path), f"cannot open: {printable(exc)}"))
            return
        try:
            for msg in reader:
                count += 1
                yield count, msg
        except Exception as exc:  # noqa: BLE001 - parse errors differ per format
            self.issues.append(
                LogIssue(count + 1, "frame", "", f"log ends in a parse error after frame {count}: "
                         f"{type(exc).__name__}: {printable(exc)}")
            )
        finally:
            try:
                reader.stop()
            except Exception:  # noqa: BLE001 - closing a truncated file may fail again
                pass
