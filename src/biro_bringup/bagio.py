"""rosbag2 MCAP bags with the `rosbags` library: our types, a crash-safe writer, ride splitting.

No rclpy here: the recorder node only feeds `RideRecorder.on_message(topic, type, cdr, t_ns)`.

Crash safety: rosbags' MCAP writer keeps a 1 MiB chunk in memory and writes the MCAP footer and
metadata.yaml only on close, so a `kill -9` would leave an unreadable file. `CrashSafeMcapWriter`
closes a chunk every `flush_interval_s` and writes it together with a provisional DataEnd +
Footer (summary offset 0: readers scan the data section) in one `pwrite`, so the file on disk is
always a valid MCAP ending with its last complete chunk; metadata.yaml is written at open and
rewritten (atomically) after each flush. The final `close()` writes the full summary as usual.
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
        self.write_metadata()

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
        tmp.write_text(text, "utf8")
        tmp.replace(self.metapath)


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

    @property
    def current(self) -> Path | None:
        return self._writer.path if self._writer is not None else None

    def _bag_path(self, t_ns: int) -> Path:
        stamp = datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC).strftime("%Y%m%dT%H%M%SZ")
        base = self.config.output_dir / f"ride_{stamp}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = base.with_name(f"{base.name}_{n}")
        return path

    def _open(self, t_ns: int) -> None:
        self.config.output_dir.mkdir(parents=True, exist_ok=True)
        path = self._bag_path(t_ns)
        self._writer = CrashSafeWriter(path)
        self._writer.set_custom_data("biro_recorder", "1")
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
        ride = topic.startswith(RIDE_PREFIX)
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
        if self._writer is None:
            self._open(t_ns)
        self._write(p)
        if time.monotonic() - self._last_flush >= self.config.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()
        self._last_flush = time.monotonic()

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
