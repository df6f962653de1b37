"""Open any RIDE through one function: `load_ride(path)` asks the registered readers which one fits.

Why a registry: every command that takes a RIDE (diagnose, fit, elevation, report) must open every
kind of ride the project records, but `biro_core` is the bottom layer and may not import the
packages that own the formats. So (as python-can does with its interfaces) each owner registers
its reader: the telemetry CSV here in the core, the rosbag2 bag in biro_bringup (rosbags, no rclpy),
the candump/ASC/BLF log in biro_can_bridge. They are found through the entry-point group
`biro.ride_readers` (pyproject.toml; see `biro_core.plugins`), or registered at run time with
`register_reader`.

Every refusal is a one-line `BiroInputError` naming the file, with anything quoted from the input
made terminal-safe (`errors.printable`): a missing path, an empty or binary file, a file no reader
fits (the message lists the formats known), and whatever a reader itself finds wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from biro_core import plugins
from biro_core.errors import BiroInputError, printable
from biro_core.telemetry import Telemetry, read_telemetry

GZIP_MAGIC = b"\x1f\x8b"
SNIFF_BYTES = 8192
MESSAGE_LIMIT = 400  # characters of a reader's refusal that are shown


@dataclass(frozen=True)
class RideReader:
    """One ride format: `matches(path)` says whether it is this format (cheaply: suffix, a few bytes),
    `read(path)` returns the ride as Telemetry or raises BiroInputError, `describe` names it for users."""

    name: str
    matches: Callable[[Path], bool]
    read: Callable[[Path], Telemetry]
    describe: str


_registered: list[RideReader] = []


def register_reader(
    name: str, matches: Callable[[Path], bool], read: Callable[[Path], Telemetry], describe: str
) -> RideReader:
    """Add a ride format at run time (one of the same name is replaced); it is asked before the
    entry-point readers and the telemetry CSV."""
    reader = RideReader(name, matches, read, describe)
    _registered[:] = [r for r in _registered if r.name != name]
    _registered.append(reader)
    return reader


def unregister_reader(name: str) -> None:
    """Remove a reader added with `register_reader` (tests)."""
    _registered[:] = [r for r in _registered if r.name != name]


def _looks_binary(head: bytes) -> bool:
    """NUL bytes or many control bytes: not a text file (gzip is recognised before this is asked)."""
    if b"\x00" in head:
        return True
    control = sum(1 for b in head if b < 32 and b not in (9, 10, 12, 13))
    return control > max(2, len(head) // 100)


def _head(path: Path) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(SNIFF_BYTES)
    except OSError as exc:
        raise BiroInputError(f"{printable(path, 200)}: cannot read ({printable(exc.strerror or exc)})") from None


CSV_SUFFIXES = (".csv", ".csv.gz", ".txt", ".tsv")


def _is_telemetry_csv(path: Path) -> bool:
    """A `.csv` (or `.csv.gz`, `.txt`) file, or any text file whose head names the `t_s` column."""
    if not path.is_file():
        return False
    if path.name.lower().endswith(CSV_SUFFIXES):
        return True
    head = _head(path)
    if head[:2] == GZIP_MAGIC or _looks_binary(head):
        return False
    text = head.decode("utf-8", errors="replace")
    return "biro-telemetry" in text or any("t_s" in line.split(",")[0] for line in text.splitlines()[:50])


def _read_telemetry_csv(path: Path) -> Telemetry:
    head = _head(path)
    if head[:2] != GZIP_MAGIC and _looks_binary(head):
        raise BiroInputError(f"{printable(path, 200)}: a binary file, not a telemetry CSV")
    return read_telemetry(path)


TELEMETRY_CSV = RideReader(
    "telemetry CSV", _is_telemetry_csv, _read_telemetry_csv, "telemetry CSV v1 (.csv, .csv.gz; contract §1)"
)


def readers() -> list[RideReader]:
    """Every reader in the order they are asked: run-time ones, the entry points, the telemetry CSV."""
    objs, _failed = plugins.load_group(plugins.READERS_GROUP)
    found = [obj for _name, obj in objs if isinstance(obj, RideReader)]
    return [*_registered, *found, TELEMETRY_CSV]


def known_formats() -> list[str]:
    """What `load_ride` can open here, and the formats whose package failed to load (with why)."""
    objs, failed = plugins.load_group(plugins.READERS_GROUP)
    bad = [f"{name} (not a RideReader)" for name, obj in objs if not isinstance(obj, RideReader)]
    return [r.describe for r in readers()] + [f"unavailable: {printable(f, 160)}" for f in (*failed, *bad)]


def find_reader(path: Path) -> RideReader | None:
    """The first reader whose `matches` accepts `path`."""
    for reader in readers():
        try:
            if reader.matches(path):
                return reader
        except OSError:
            continue
    return None


def load_ride(path: str | Path) -> Telemetry:
    """Open a RIDE of any registered format; BiroInputError (one line, naming the file) when it cannot."""
    p = Path(path)
    where = printable(p, 200)
    if not p.exists():
        raise BiroInputError(f"{where}: no such file or directory")
    if p.is_file() and p.stat().st_size == 0:
        raise BiroInputError(f"{where}: empty file, not a ride")
    reader = find_reader(p)
    if reader is None:
        kind = "directory" if p.is_dir() else "file"
        raise BiroInputError(f"{where}: no reader for this {kind}; formats known: {'; '.join(known_formats())}")
    try:
        return reader.read(p)
    except BiroInputError as exc:
        text = " ".join(str(exc).split())  # one line
        safe = printable(text, MESSAGE_LIMIT)
        if safe == str(exc):
            raise
        raise BiroInputError(safe) from exc
    except Exception as exc:  # noqa: BLE001 - a damaged file makes third-party parsers raise anything
        raise BiroInputError(
            f"{where}: cannot read as {reader.name} ({type(exc).__name__}: {printable(exc, 160)})"
        ) from exc

