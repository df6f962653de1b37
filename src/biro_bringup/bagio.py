"""rosbag2 MCAP bags with the `rosbags` library: our types, a crash-safe writer, ride splitting.

No rclpy here: the recorder node only feeds `RideRecorder.on_message(topic, type, cdr, t_ns)`.

Crash safety: rosbags' MCAP writer keeps a 1 MiB chunk in memory and writes the MCAP footer and
metadata.yaml only on close, so a `kill -9` would leave an unreadable file. `CrashSafeMcapWriter`
closes a chunk every `flush_interval_s` and writes it together with a provisional DataEnd +
Footer (summary offset 0: readers scan the data section) in one `pwrite`, so the file on disk is
always a valid MCAP ending with its last complete chunk; metadata.yaml is written at open and
rewritten (atomically) after each flush. The final `close()` writes the full summary as usual
(a Footer pointing at it: `is_closed`); a bag whose MCAP ends otherwise was cut short (kill -9,
power loss) and `repair_bag` (run by the recorder at start, and by the bag reader on a copy)
makes it whole again, saying how much was lost: at most the chunk being filled, i.e. the last
`flush_interval_s` of messages, plus the bytes of a torn last write.

Privacy: bag folders are 0700 and their files 0600 (the rides say where a customer drove); a
bag's name is checked to stay inside the record folder (`bag_dir_in`: no "..", no "/").
"""

from __future__ import annotations

import io
import os
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from biro_core.rostime import NS_PER_S, join_ns, stamp_to_ns

MCAP_MAGIC = b"\x89MCAP0\r\n"
DIR_MODE, FILE_MODE = 0o700, 0o600
FLUSH_KEY = "biro_flush_interval_s"  # custom_data: how much a crash can lose (one chunk)

OWN_PACKAGE = "biro_interfaces"

# Topics of the graph and their types (agreed across the team; see docs/ros.md).
GRAPH_TOPICS: dict[str, str] = {
    "/biro/motor": "biro_interfaces/msg/MotorState",
    "/biro/battery": "sensor_msgs/msg/BatteryState",
    "/biro/pressure": "sensor_msgs/msg/FluidPressure",
    "/biro/ambient_temperature": "sensor_msgs/msg/Temperature",
    "/biro/humidity": "sensor_msgs/msg/RelativeHumidity",
    "/biro/fix": "sensor_msgs/msg/NavSatFix",
    "/biro/gnss": "biro_interfaces/msg/GnssStatus",
    "/biro/rental": "biro_interfaces/msg/RentalInfo",
    "/biro/elevation": "biro_interfaces/msg/ElevationEstimate",
    "/biro/energy": "biro_interfaces/msg/EnergyEstimate",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
SPEED_TOPIC = "/biro/motor"
RIDE_PREFIX = "/biro/"


def msg_dirs() -> list[Path]:
    """Where our .msg files are: the source tree (editable install) or the venv's share/."""
    here = Path(__file__).resolve().parent
    import sys

    cands = [here.parent / OWN_PACKAGE / "msg", Path(sys.prefix) / "share" / OWN_PACKAGE / "msg"]
    return [p for p in cands if p.is_dir() and any(p.glob("*.msg"))]


@lru_cache(maxsize=1)
def typestore() -> Any:
    """ROS 2 Jazzy types plus ours, registered from the .msg files (so type hashes = rosidl's)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    dirs = msg_dirs()
    if not dirs:
        raise FileNotFoundError(f"no {OWN_PACKAGE}/msg/*.msg found (looked beside {Path(__file__).parent})")
    types: dict[str, Any] = {}
    for f in sorted(dirs[0].glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"{OWN_PACKAGE}/msg/{f.stem}"))
    store.register(types)
    return store


def header_stamp_ns(msg: Any) -> int | None:
    """header.stamp of a decoded message in ns, None when it has none or it is zero."""
    h = getattr(msg, "header", None)
    if h is None:
        return None
    return stamp_to_ns(h.stamp) or None


@lru_cache(maxsize=256)
def header_first(msgtype: str) -> bool:
    """True when the type's first field is std_msgs/Header (its stamp then sits at CDR offset 4)."""
    try:
        fields = typestore().fielddefs[msgtype][1]
    except KeyError:
        return False
    if not fields:
        return False
    _name, (kind, ref) = fields[0]
    return getattr(kind, "name", str(kind)) == "NAME" and ref == "std_msgs/msg/Header"


def cdr_header_stamp_ns(data: bytes | memoryview, msgtype: str) -> int | None:
    """header.stamp of a serialized message without decoding it (None: no header, or zero)."""
    if len(data) < 12 or not header_first(msgtype):
        return None
    little = data[1] == 1  # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    ns = join_ns(sec, nsec)
    return ns if ns > 0 else None


# ---- crash-safe MCAP ---------------------------------------------------------------------------

def _tail_records() -> bytes:
    """DataEnd (crc 0) + Footer with summary_start 0 + magic: the end of a valid summary-less MCAP."""
    data_end = b"\x0f" + struct.pack("<Q", 4) + struct.pack("<I", 0)
    footer = b"\x02" + struct.pack("<Q", 20) + struct.pack("<QQI", 0, 0, 0)
    return data_end + footer + MCAP_MAGIC


class _OffsetBuffer(io.BytesIO):
    """In-memory stand-in for the file: tell() reports the file offset the bytes will land at."""

    def __init__(self, base: int) -> None:
        super().__init__()
        self.base = base

    def tell(self) -> int:
        return self.base + super().tell()


class CrashSafeMcapWriter(McapWriter):
    """rosbags' McapWriter whose file is a valid MCAP after every chunk (see module doc)."""

    fsync = True

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        self.bio.flush()
        self._tail = self.bio.tell()
        os.pwrite(self.bio.fileno(), _tail_records(), self._tail)
        self._sync()

    def _sync(self) -> None:
        if self.fsync:
            os.fsync(self.bio.fileno())

    def close_chunk(self) -> None:
        real = self.bio
        buf = _OffsetBuffer(self._tail)
        self.bio = buf  # type: ignore[assignment]
        try:
            super().close_chunk()
        finally:
            self.bio = real
        real.flush()
        data = buf.getvalue()
        # One write: the chunk, its message indexes and a new provisional end replace the old end.
        os.pwrite(real.fileno(), data + _tail_records(), self._tail)
        self._tail += len(data)
        real.seek(self._tail)
        self._sync()

    def flush_chunk(self) -> bool:
        """Close the pending chunk if it holds anything; True when something was written."""
        if self.chunk.bio.tell():
            self.close_chunk()
            return True
        return False

    def close(self, version: int, metadata: str) -> None:
        self.bio.seek(self._tail)
        super().close(version, metadata)  # the summary is longer than the provisional end it replaces
        if self.fsync:
            fd = os.open(self.path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


class CrashSafeWriter(Writer):
    """rosbags Writer (MCAP, version 9) with a crash-safe file and an early metadata.yaml."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: CrashSafeMcapWriter}

    def __init__(self, path: Path | str) -> None:
        super().__init__(path, version=9, storage_plugin=StoragePlugin.MCAP)

    def open(self) -> None:
        super().open()
        make_private(self.path)
        self.write_metadata()

    def close(self) -> None:
        super().close()
        make_private(self.path)

    def flush(self) -> None:
        """Write the pending chunk and an up-to-date metadata.yaml (both survive kill -9)."""
        storage = self.storage
        if isinstance(storage, CrashSafeMcapWriter) and storage.flush_chunk():
            self.write_metadata()

    def add_connection(self, *args: Any, **kwargs: Any) -> Any:
        conn = super().add_connection(*args, **kwargs)
        self.write_metadata()
        return conn

    def write_metadata(self) -> None:
        """metadata.yaml for what is in the file so far (rosbags' close() format)."""
        import yaml
        from rosbags.interfaces import ConnectionExtRosbag2
        from rosbags.rosbag2.metadata import dump_qos_v9

        assert self.storage is not None
        count = sum(self.counts.values())
        start = self.min_timestamp if count else 0
        duration = max(0, self.max_timestamp - self.min_timestamp) if count else 0
        name = self.storage.path.name
        meta = {"rosbag2_bagfile_information": {
            "version": self.version, "storage_identifier": "mcap", "relative_file_paths": [name],
            "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msgtype,
                                    "serialization_format": c.ext.serialization_format,
                                    "offered_qos_profiles": dump_qos_v9(c.ext.offered_qos_profiles),
                                    "type_description_hash": c.digest},
                 "message_count": self.counts[c.id]}
                for c in self.connections if isinstance(c.ext, ConnectionExtRosbag2)],
            "compression_format": "", "compression_mode": "",
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": self.custom_data or None, "ros_distro": "rosbags",
        }}
        # PyYAML's C dumper: ~1 ms instead of ruamel's ~18 ms, at every flush (1 Hz).
        text = yaml.dump(meta, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), default_flow_style=False,
                         sort_keys=False)
        tmp = self.metapath.with_suffix(".yaml.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
        with os.fdopen(fd, "w", encoding="utf8") as f:
            f.write(text)
        tmp.replace(self.metapath)


def make_private(bag: Path) -> None:
    """The bag folder 0700, its files 0600 (whatever the umask was when rosbags created them)."""
    os.chmod(bag, DIR_MODE)
    for f in bag.iterdir():
        if f.is_file():
            os.chmod(f, FILE_MODE)


def bag_dir_in(output_dir: Path, name: str) -> Path:
    """`output_dir / name` for a bag name that stays inside `output_dir`: a ride id or label from
    a message or parameter with "..", "/", a NUL or a leading "." is refused (BiroInputError)."""
    from biro_core.errors import BiroInputError, printable

    if (not name or name in (".", "..") or name.startswith(".") or any(c in name for c in "/\\\0")
            or len(name) > 200):
        raise BiroInputError(f"bag name {printable(name, 80)!r} refused: it must be one plain folder name "
                             "inside the record folder")
    out = Path(output_dir).resolve()
    path = (out / name).resolve()
    if path.parent != out:
        raise BiroInputError(f"bag name {printable(name, 80)!r} refused: it leads outside {out}")
    return path


def is_closed(bag: Path) -> bool:
    """True when the bag's MCAP was closed (ends with a Footer pointing at a summary); False when it
    was cut short: a provisional end (summary_start 0, CrashSafeMcapWriter) or a torn tail. Bags
    of other tools are judged the same way, by their file, not by a mark of ours."""
    files = sorted(Path(bag).glob("*.mcap"))
    if not files:
        return False
    with files[0].open("rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size < 2 * len(MCAP_MAGIC) + 29:
            return False
        f.seek(size - len(MCAP_MAGIC) - 29)
        tail = f.read()
    if not tail.endswith(MCAP_MAGIC) or tail[0] != 0x02:
        return False
    (summary_start,) = struct.unpack_from("<Q", tail, 9)
    return summary_start > 0


@dataclass
class Repair:
    """What `repair_bag` did: messages kept, the bag time they reach, bytes of a torn write dropped."""

    bag: Path
    messages: int
    last_ns: int
    bytes_dropped: int
    flush_interval_s: float

    def __str__(self) -> str:
        torn = f", {self.bytes_dropped} bytes of a torn last write dropped" if self.bytes_dropped else ""
        until = datetime.fromtimestamp(self.last_ns / NS_PER_S, tz=UTC).strftime("%Y-%m-%d %H:%M:%S UTC") \
            if self.last_ns else "-"
        return (f"{self.bag.name}: cut short (recorder killed or power lost); repaired: {self.messages} messages "
                f"kept, up to {until}; lost: at most the last chunk (<= {self.flush_interval_s:g} s of messages)"
                f"{torn}")


def _flush_interval(bag: Path, default: float) -> float:
    import yaml

    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return float((meta.get("custom_data") or {})[FLUSH_KEY])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return default


def repair_bag(bag: Path, flush_interval_s: float = 1.0) -> Repair | None:
    """Make a bag cut short whole again, in place: cut a torn MCAP tail (repair_mcap), then rewrite
    it through the writer (full summary, metadata.yaml matching the file, closed mark). None when
    the bag was closed properly. Messages are copied as stored (raw CDR, bag times)."""
    import shutil

    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if is_closed(bag):
        return None
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise ValueError(f"{bag}: no .mcap file in the bag")
    flush_interval_s = _flush_interval(bag, flush_interval_s)  # the recorder's own, noted in the bag
    dropped = repair_mcap(files[0])
    tmp = bag.with_name(f".{bag.name}.repair")
    shutil.rmtree(tmp, ignore_errors=True)
    n, last = 0, 0
    reader = Reader(bag)
    reader.open()
    try:
        writer = CrashSafeWriter(tmp)
        writer.open()
        conns, known = {}, None
        for c in reader.connections:
            fmt = dict(serialization_format=c.ext.serialization_format, offered_qos_profiles=c.ext.offered_qos_profiles)
            if c.msgdef.data:
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest, **fmt)
                continue
            # its schema record was in the torn chunk (a bag cut before its first chunk was whole): none of its
            # messages survived, and copied as is its empty definition would not match its type hash, which
            # makes every reader refuse the whole bag; ours is the recorder's own, else the topic is left out
            known = known or typestore()
            if c.msgtype in known.types:
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=known, **fmt)
        for c, t_ns, raw in reader.messages([c for c in reader.connections if c.id in conns]):
            writer.write(conns[c.id], t_ns, raw)
            n += 1
            last = max(last, t_ns)
        writer.set_custom_data("biro_repaired", f"{n} messages kept, {dropped} bytes dropped")
        writer.set_custom_data(FLUSH_KEY, f"{flush_interval_s:g}")
        writer.close()
    finally:
        reader.close()
    # swap: the repaired bag takes the original's name; its .mcap keeps the original file name
    (tmp / f"{tmp.name}.mcap").rename(tmp / files[0].name)
    meta = (tmp / "metadata.yaml").read_text().replace(f"{tmp.name}.mcap", files[0].name)
    (tmp / "metadata.yaml").write_text(meta)
    make_private(tmp)
    old = bag.with_name(f".{bag.name}.cut")
    bag.rename(old)
    tmp.rename(bag)
    shutil.rmtree(old, ignore_errors=True)
    return Repair(bag, n, last, dropped, flush_interval_s)


def repair_bags(output_dir: Path, flush_interval_s: float = 1.0) -> list[Repair]:
    """Repair every bag under `output_dir` that was cut short (the recorder's start)."""
    out = []
    for meta in sorted(Path(output_dir).glob("ride_*/metadata.yaml")):
        r = repair_bag(meta.parent, flush_interval_s)
        if r is not None:
            out.append(r)
    return out


def repair_mcap(path: Path) -> int:
    """Make a truncated MCAP (power loss mid-write) readable: cut after the last complete record
    and append DataEnd + Footer. Returns the number of bytes dropped (0: file was fine)."""
    data = path.read_bytes()
    if data.endswith(MCAP_MAGIC) and len(data) >= 8 + 37:
        return 0
    if not data.startswith(MCAP_MAGIC):
        raise ValueError(f"{path}: not an MCAP file (bad magic)")
    pos = len(MCAP_MAGIC)
    good = pos
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + size
        if end > len(data) or op in (0x02, 0x0F):
            break
        pos = end
        if op in (0x01, 0x03, 0x04, 0x06, 0x07):  # header, schema, channel, chunk, message index
            good = pos
    with path.open("r+b") as f:
        f.truncate(good)
        f.seek(good)
        f.write(_tail_records())
    return len(data) - good


# ---- ride recorder (pure logic) ----------------------------------------------------------------

@dataclass
class RecorderConfig:
    output_dir: Path
    park_speed_mps: float = 0.1
    park_time_s: float = 120.0
    flush_interval_s: float = 1.0
    preroll_s: float = 10.0  # kept while parked, written at the start of the next ride
    time_source: str = "header"  # bag time: "header" = ride (bus) time, "receive" = arrival time
    early_limit: int = 500  # non-ride messages held until the ride clock is known
    min_free_mb: float = 50.0  # below this free space the bag is closed and recording pauses
    resume_free_mb: float = 100.0  # recording resumes (a new bag) once this much is free again
    retention_max_mb: float = 0.0  # > 0: the ride bags together stay below this; oldest deleted first
    ride_prefix: str = RIDE_PREFIX  # "/<ns>/biro/" for a namespaced graph


def free_mb(path: Path) -> float:
    """Free space for an unprivileged writer on the filesystem of `path` (or of its nearest existing
    parent: the record folder may not exist yet), MB."""
    path = Path(path)
    while not path.exists() and path != path.parent:
        path = path.parent
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize / 1e6


def bag_size_mb(bag: Path) -> float:
    return sum(f.stat().st_size for f in bag.iterdir() if f.is_file()) / 1e6


@dataclass
class _Pending:
    topic: str
    msgtype: str
    data: bytes
    t_ns: int


@dataclass
class RideRecorder:
    """One bag per ride: opens on the first message, closes after the car stood still for
    `park_time_s` (speed from /biro/motor, measured in the messages' own header time), and opens
    the next bag when the car moves again, starting with the last `preroll_s` of parked data."""

    config: RecorderConfig
    log: Callable[[str], None] = print
    bags: list[Path] = field(default_factory=list)
    dropped: int = 0
    _writer: CrashSafeWriter | None = None
    _conns: dict[tuple[str, str], Any] = field(default_factory=dict)
    _still_since: int | None = None
    _parked: bool = False
    _preroll: deque = field(default_factory=deque)
    _early: list = field(default_factory=list)
    _ride_clock: int | None = None
    _last_t: int = 0
    _last_flush: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)  # written, per topic
    received: dict[str, int] = field(default_factory=dict)  # handed in, per topic
    free_space: Callable[[Path], float] = free_mb  # (a test may give a fake filesystem)
    disk_full: bool = False  # paused: too little space; messages meanwhile are counted in `lost_disk_full`
    lost_disk_full: int = 0
    disk_full_events: int = 0
    deleted: list[Path] = field(default_factory=list)  # removed by the retention policy, oldest first
    last_problem: str = ""

    @property
    def current(self) -> Path | None:
        return self._writer.path if self._writer is not None else None

    def _bag_path(self, t_ns: int) -> Path:
        stamp = datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC).strftime("%Y%m%dT%H%M%SZ")
        base = bag_dir_in(self.config.output_dir, f"ride_{stamp}")
        path, n = base, 1
        while path.exists():
            n += 1
            path = base.with_name(f"{base.name}_{n}")
        return path

    # -- space ----------------------------------------------------------------------------
    def enforce_retention(self) -> list[Path]:
        """Oldest-first retention (when `retention_max_mb` > 0): delete the oldest closed ride bags
        until the bags together fit, never the one being written. Returns what was deleted."""
        import shutil

        limit = self.config.retention_max_mb
        if limit <= 0 or not self.config.output_dir.is_dir():
            return []
        bags = sorted(p.parent for p in self.config.output_dir.glob("ride_*/metadata.yaml"))
        sizes = {b: bag_size_mb(b) for b in bags}
        total = sum(sizes.values())
        gone = []
        for b in bags:  # names are ride_<UTC start>: sorted = oldest first
            if total <= limit:
                break
            if self.current is not None and b == self.current:
                continue
            shutil.rmtree(b, ignore_errors=True)
            total -= sizes[b]
            gone.append(b)
            self.log(f"retention: deleted the oldest bag {b.name} ({sizes[b]:.1f} MB; bags now {total:.1f} MB, "
                     f"limit {limit:g} MB)")
        self.deleted += gone
        return gone

    def _space_ok(self) -> bool:
        """Check the free space (at each flush and before a bag opens); close the bag and pause
        below min_free_mb, resume at resume_free_mb."""
        try:
            free = self.free_space(self.config.output_dir)
        except OSError:
            return not self.disk_full
        if not self.disk_full and free < self.config.min_free_mb:
            self.enforce_retention()
            free = self.free_space(self.config.output_dir)
        if not self.disk_full and free < self.config.min_free_mb:
            self.disk_full = True
            self.disk_full_events += 1
            self.last_problem = (f"disk full: {free:.1f} MB free < {self.config.min_free_mb:g} MB; bag closed, "
                                 f"recording paused until {self.config.resume_free_mb:g} MB are free")
            self.log(self.last_problem)
            self.close()
        elif self.disk_full and free >= self.config.resume_free_mb:
            self.disk_full = False
            self.log(f"disk space back ({free:.1f} MB free): recording resumes in a new bag "
                     f"({self.lost_disk_full} messages not recorded meanwhile)")
        return not self.disk_full

    def set_flush_interval(self, seconds: float) -> None:
        """A new chunk period; the open bag's metadata says it from its next flush (a crash loses at most
        the last chunk, which is cut with the current period)."""
        self.config.flush_interval_s = seconds
        if self._writer is not None:
            self._writer.set_custom_data(FLUSH_KEY, f"{seconds:g}")

    def _open(self, t_ns: int) -> None:
        self.config.output_dir.mkdir(parents=True, exist_ok=True, mode=DIR_MODE)
        self.enforce_retention()
        path = self._bag_path(t_ns)
        self._writer = CrashSafeWriter(path)
        self._writer.set_custom_data("biro_recorder", "1")
        self._writer.set_custom_data(FLUSH_KEY, f"{self.config.flush_interval_s:g}")
        self._writer.open()
        self._conns = {}
        self.bags.append(path)
        self._last_flush = time.monotonic()
        self.log(f"recording ride to {path}")

    def _write(self, p: _Pending) -> None:
        assert self._writer is not None
        key = (p.topic, p.msgtype)
        conn = self._conns.get(key)
        if conn is None:
            conn = self._writer.add_connection(p.topic, p.msgtype, typestore=typestore())
            self._conns[key] = conn
        # Bag time never goes back: streams from different publishers arrive a few ms out of
        # order, and a bag cut by kill -9 (no index) is only readable in timestamp order. The
        # messages keep their own header stamps; only the bag's index time is clamped.
        t = max(p.t_ns, self._last_t)
        self._last_t = t
        self._writer.write(conn, t, p.data)
        self.counts[p.topic] = self.counts.get(p.topic, 0) + 1

    def bag_time(self, topic: str, t_ns: int, header_ns: int | None) -> int | None:
        """The bag timestamp of a message: with time_source "header", ride topics (/biro/*) get
        their header stamp (bus time: a bag recorded from a 20x replay then replays at ride pace)
        and others the ride clock (latest ride stamp); None = hold it, the ride clock is unknown."""
        if self.config.time_source != "header":
            return t_ns
        ride = topic.startswith(self.config.ride_prefix)
        if ride and header_ns:
            self._ride_clock = header_ns if self._ride_clock is None else max(self._ride_clock, header_ns)
            return header_ns
        if self._ride_clock is None and ride:
            return t_ns  # ride data without a stamp: never held back
        return self._ride_clock

    def on_message(self, topic: str, msgtype: str, data: bytes, t_ns: int, speed_mps: float | None = None,
                   header_ns: int | None = None) -> None:
        """Record one serialized (CDR) message received at `t_ns` (node clock) with its header
        stamp `header_ns` (None if it has none); for /biro/motor also its vehicle_speed_mps,
        which drives the ride splitting."""
        self.received[topic] = self.received.get(topic, 0) + 1
        t_bag = self.bag_time(topic, t_ns, header_ns)
        if t_bag is None:
            if len(self._early) < self.config.early_limit:
                self._early.append(_Pending(topic, msgtype, bytes(data), t_ns))
            else:
                self.dropped += 1
            return
        if self._early:
            early, self._early = self._early, []
            for e in early:
                self.received[e.topic] -= 1  # counted when it came in
                self.on_message(e.topic, e.msgtype, e.data, t_bag)
        p = _Pending(topic, msgtype, bytes(data), t_bag)
        t_ns = t_bag
        clock = t_bag
        if speed_mps is not None:
            if speed_mps < self.config.park_speed_mps:
                if self._still_since is None:
                    self._still_since = clock
                elif not self._parked and clock - self._still_since >= self.config.park_time_s * NS_PER_S:
                    self._parked = True
                    if self._writer is not None:
                        self.log(f"parked for {self.config.park_time_s:g} s: closing {self._writer.path.name}")
                        self.close()
            else:
                self._still_since = None
                if self._parked:
                    self._parked = False
                    self._open(self._preroll[0].t_ns if self._preroll else t_ns)
                    while self._preroll:
                        self._write(self._preroll.popleft())
        if self._parked:
            self._preroll.append(p)
            while self._preroll and (t_ns - self._preroll[0].t_ns) >= self.config.preroll_s * NS_PER_S:
                self._preroll.popleft()
                self.dropped += 1
            return
        if self.disk_full or (self._writer is None and not self._space_ok()):
            self.lost_disk_full += 1
            if time.monotonic() - self._last_flush >= self.config.flush_interval_s:
                self._last_flush = time.monotonic()
                self._space_ok()
            return
        if self._writer is None:
            self._open(t_ns)
        self._write(p)
        if time.monotonic() - self._last_flush >= self.config.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the pending chunk (if space allows; else close the bag and pause)."""
        self._last_flush = time.monotonic()
        if not self._space_ok() or self._writer is None:  # (checked paused too: that is how it resumes)
            return
        try:
            self._writer.flush()
        except OSError as exc:  # ENOSPC despite the reserve: the file on disk ends at its last chunk
            self.disk_full = True
            self.disk_full_events += 1
            self.last_problem = f"write failed ({exc}); bag abandoned at its last complete chunk, paused"
            self.log(self.last_problem)
            w, self._writer = self._writer, None
            try:
                w.close()
            except Exception:  # noqa: BLE001 - no room for a summary: the next start repairs it
                pass

    def close(self) -> None:
        """Close the current bag (full MCAP summary and final metadata.yaml). Messages still held
        for want of a ride clock are written with their arrival time first."""
        if self._early:
            early, self._early = self._early, []
            if self._writer is None and not self._parked:
                self._open(early[0].t_ns)
            if self._writer is not None:
                for e in early:
                    self._write(e)
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()
            self.log(f"closed {w.path} ({sum(w.counts.values())} messages)")


def read_messages(bag: Path | str, topics: Iterable[str] | None = None):
    """Yield (topic, msgtype, bag_time_ns, decoded message) from a bag, in time order."""
    from rosbags.highlevel import AnyReader

    bag = Path(bag)
    paths = [bag]
    with AnyReader(paths, default_typestore=typestore()) as reader:
        wanted = None if topics is None else set(topics)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:  # (AnyReader reads every connection when given none)
            return
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t_ns, reader.deserialize(raw, conn.msgtype)
