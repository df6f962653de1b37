"""The Biro CAN codec: frames <-> physical signals with the project DBC (pure, no ROS).

Why our own layer over cantools: cantools `decode` does no range check and knows nothing of
the DBC's "not available" raw values, DLC mistakes or message timeouts. Here every decoded
signal is either a checked physical value in the DBC's unit or NaN (not available or out of
range, with the reason reported), and a wrong-length or unknown frame is reported, never decoded.

Signs (see biro.dbc): wheel speed positive forward; motor DC current positive driving,
negative recuperating; wheel torque positive propelling; pack current **positive when the
battery discharges** (as the telemetry CSV; the ROS node flips it for sensor_msgs/BatteryState).

`write_ride_log` turns a telemetry ride into a candump/asc/blf log at the DBC rates;
`read_log_telemetry` decodes such a log back into contract telemetry columns.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import numpy as np

from biro_core.errors import BiroInputError

DBC_PATH = Path(__file__).with_name("biro.dbc")
WHEEL_RADIUS_M = 0.2526  # paper Table 2 (M / F); contract biro profile
MOTOR_CHANNEL = "can0"  # CAN_Motor
COMFORT_CHANNEL = "can1"  # CAN_Comfort
BUS_CHANNEL = {"CAN_Motor": MOTOR_CHANNEL, "CAN_Comfort": COMFORT_CHANNEL}

# Transmission offset of each message inside its cycle, s: an 8-byte frame at 250 kbit/s takes
# about 0.5 ms on the wire, so frames of one cycle follow each other, never share a stamp.
# BMS_PACK opens the 20 ms motor cycle and is the master clock of read_log_telemetry.
PHASE_S: dict[str, float] = {
    "BMS_PACK": 0.0,
    "MOTOR_L": 0.0006,
    "MOTOR_R": 0.0012,
    "PEDALS": 0.0016,
    "RENTAL": 0.0003,
    "GNSS_POS": 0.0008,
    "GNSS_STAT": 0.0014,
    "ENV_BME280": 0.0020,
}
MASTER_MESSAGE = "BMS_PACK"
GAP_S = 1.5  # a ride column with no finite sample within this time is "not available" there


@dataclass(frozen=True)
class SignalInfo:
    """One DBC signal: physical = raw * scale + offset, valid in [minimum, maximum]."""

    name: str
    message: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    na_raw: int | None

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1


@dataclass(frozen=True)
class MessageInfo:
    """One DBC message with what the receiver needs: id, DLC, cycle time, bus."""

    name: str
    frame_id: int
    dlc: int
    cycle_s: float
    bus: str
    signals: tuple[SignalInfo, ...]


@dataclass
class Decoded:
    """Result of decoding one frame.

    status: 'ok', 'out_of_range' (some signals NaN, see `problems`), 'bad_dlc', 'unknown_id',
    'error_frame' or 'remote_frame'. `signals` holds physical values (NaN = not available or
    rejected); it is empty unless status is ok or out_of_range.
    """

    status: str
    message: str | None
    signals: dict[str, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def _na_raw(sig: cantools.database.can.Signal) -> int | None:
    for raw, name in (sig.choices or {}).items():
        if str(name) == "NotAvailable":
            return int(raw)
    return None


class Codec:
    """Encode and decode the Biro's frames with range checks (thread-safe after construction)."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path else DBC_PATH
        try:
            self.db = cantools.database.load_file(str(path))
        except FileNotFoundError as exc:
            raise BiroInputError(f"{path}: DBC file not found") from exc
        except Exception as exc:  # cantools raises several parser error types
            raise BiroInputError(f"{path}: not a readable DBC file ({exc})") from exc
        self.dbc_path = path
        self.messages: dict[str, MessageInfo] = {}
        self.by_id: dict[int, MessageInfo] = {}
        self.signals: dict[str, SignalInfo] = {}
        self._cantools: dict[int, cantools.database.can.Message] = {}
        self._checks: dict[int, tuple] = {}
        for msg in self.db.messages:
            if msg.is_extended_frame:
                raise BiroInputError(f"{path}: message {msg.name} uses an extended id; the Biro buses do not")
            bus = ""
            if msg.dbc is not None and "BiroBus" in msg.dbc.attributes:
                bus = str(msg.dbc.attributes["BiroBus"].value)
            sigs = []
            for s in msg.signals:
                if s.byte_order != "little_endian":
                    raise BiroInputError(f"{path}: signal {s.name} is big-endian; the codec packs little-endian")
                info = SignalInfo(
                    name=s.name,
                    message=msg.name,
                    start=s.start,
                    length=s.length,
                    signed=s.is_signed,
                    scale=float(s.scale),
                    offset=float(s.offset),
                    minimum=float(s.minimum) if s.minimum is not None else -math.inf,
                    maximum=float(s.maximum) if s.maximum is not None else math.inf,
                    unit=s.unit or "",
                    na_raw=_na_raw(s),
                )
                sigs.append(info)
                self.signals[s.name] = info
            cycle = (msg.cycle_time or 0) / 1000.0
            info_m = MessageInfo(msg.name, msg.frame_id, msg.length, cycle, bus, tuple(sigs))
            self.messages[msg.name] = info_m
            self.by_id[msg.frame_id] = info_m
            self._cantools[msg.frame_id] = msg
            # (name, not-available raw, scale, offset, low, high, info, start bit, mask, sign bit)
            # for the hot decode loop; half a step of tolerance: the DBC limits are themselves
            # rounded to the scale
            self._checks[msg.frame_id] = tuple(
                (i.name, i.na_raw, i.scale, i.offset, i.minimum - abs(i.scale) / 2, i.maximum + abs(i.scale) / 2,
                 i, i.start, (1 << i.length) - 1, (1 << (i.length - 1)) if i.signed else 0)
                for i in sigs
            )

    # ---- decoding -------------------------------------------------------------------------
    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray | None,
        *,
        is_extended_id: bool = False,
        is_remote_frame: bool = False,
        is_error_frame: bool = False,
    ) -> Decoded:
        """Decode one frame. Never raises for any frame content."""
        if is_error_frame:
            return Decoded("error_frame", None, problems=["CAN error frame"])
        info = None if is_extended_id else self.by_id.get(arbitration_id)
        if info is None:
            kind = "extended " if is_extended_id else ""
            return Decoded("unknown_id", None, problems=[f"unknown {kind}id 0x{arbitration_id:X}"])
        if is_remote_frame:
            return Decoded("remote_frame", info.name, problems=[f"remote frame for {info.name}"])
        payload = bytes(data or b"")
        if len(payload) != info.dlc:
            return Decoded(
                "bad_dlc",
                info.name,
                problems=[f"{info.name} (0x{info.frame_id:X}) has DLC {len(payload)}, expected {info.dlc}"],
            )
        # all Biro signals are little-endian: one integer, then shift and mask per signal
        # (equal to cantools' raw decode, checked by the tests; several times faster)
        word = int.from_bytes(payload, "little")
        out: dict[str, float] = {}
        problems: list[str] = []
        for name, na, scale, offset, lo, hi, s, start, mask, sign in self._checks[info.frame_id]:
            r = (word >> start) & mask
            if sign and r & sign:
                r -= sign << 1
            if r == na:
                out[name] = math.nan
                continue
            v = r * scale + offset
            if not (lo <= v <= hi):
                problems.append(f"{name}={v:.6g} {s.unit} outside [{s.minimum:g}, {s.maximum:g}]".strip())
                out[name] = math.nan
                continue
            out[name] = v
        return Decoded("out_of_range" if problems else "ok", info.name, out, problems)

    def decode_message(self, msg: can.Message) -> Decoded:
        """Decode a python-can Message (the frame's flags are honoured)."""
        return self.decode(
            msg.arbitration_id,
            msg.data,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
        )

    # ---- encoding -------------------------------------------------------------------------
    def raw_of(self, signal: str, values: np.ndarray) -> np.ndarray:
        """Physical values -> raw integers: NaN -> the not-available raw value; finite values
        are clipped to the signal's [minimum, maximum] and rounded to the nearest step."""
        s = self.signals[signal]
        v = np.asarray(values, dtype=np.float64)
        finite = np.isfinite(v)
        vc = np.clip(np.where(finite, v, 0.0), s.minimum, s.maximum)
        raw = np.rint((vc - s.offset) / s.scale)
        lo = math.ceil((s.minimum - s.offset) / s.scale - 1e-9)
        hi = math.floor((s.maximum - s.offset) / s.scale + 1e-9)
        raw = np.clip(raw, max(lo, s.raw_min), min(hi, s.raw_max)).astype(np.int64)
        if s.na_raw is not None:
            raw = np.where(finite, raw, s.na_raw)
        else:
            raw = np.where(finite, raw, 0)
        return raw

    def pack(self, message: str, columns: Mapping[str, np.ndarray], n: int) -> list[bytes]:
        """Encode n frames of `message` from physical signal arrays (vectorised bit packing).

        Signals absent from `columns` are sent as not available. Equal to cantools' own
        encoder bit for bit (tests check it), but ~50x faster for whole rides.
        """
        info = self.messages[message]
        word = np.zeros(n, dtype=np.uint64)
        for s in info.signals:
            vals = columns.get(s.name)
            arr = np.full(n, np.nan) if vals is None else np.asarray(vals, dtype=np.float64)
            raw = self.raw_of(s.name, arr)
            mask = (1 << s.length) - 1
            word |= (raw.astype(np.int64) & mask).astype(np.uint64) << np.uint64(s.start)
        data = word.astype("<u8").tobytes()
        return [data[8 * i : 8 * i + info.dlc] for i in range(n)]

    def encode(self, message: str, values: Mapping[str, float]) -> bytes:
        """Encode one frame from physical values (missing or NaN -> not available)."""
        cols = {k: np.array([v], dtype=np.float64) for k, v in values.items()}
        return self.pack(message, cols, 1)[0]

    def quantize(self, signal: str, values: np.ndarray) -> np.ndarray:
        """What the receiver will read for these physical values: clipped, rounded, NaN kept."""
        s = self.signals[signal]
        v = np.asarray(values, dtype=np.float64)
        q = self.raw_of(signal, v) * s.scale + s.offset
        return np.where(np.isfinite(v), q, np.nan)


# ---- timeouts -----------------------------------------------------------------------------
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


# ---- ride -> frames ------------------------------------------------------------------------
def _interp_finite(t: np.ndarray, x: np.ndarray, tq: np.ndarray, gap_s: float = GAP_S) -> np.ndarray:
    """Linear interpolation over the finite samples only; NaN where no finite sample lies
    within gap_s of the query time (the signal is then sent as not available)."""
    ok = np.isfinite(x) & np.isfinite(t)
    if not np.any(ok):
        return np.full(tq.shape, np.nan)
    tf, xf = t[ok], x[ok]
    y = np.interp(tq, tf, xf)
    idx = np.clip(np.searchsorted(tf, tq), 0, tf.size - 1)
    near = np.minimum(np.abs(tf[idx] - tq), np.abs(tf[np.maximum(idx - 1, 0)] - tq))
    y[near > gap_s] = np.nan
    return y


def _ride_array(ride: Mapping[str, np.ndarray], name: str, n: int) -> np.ndarray | None:
    if name not in ride:
        return None
    arr = np.asarray(ride[name], dtype=np.float64).reshape(-1)
    if arr.shape[0] != n:
        raise BiroInputError(f"ride column {name!r} has {arr.shape[0]} values, t_s has {n}")
    return arr


def _meta_float(meta: Mapping[str, str], key: str) -> float:
    try:
        return float(str(meta[key]).strip())
    except (KeyError, ValueError):
        return math.nan


def _start_epoch(meta: Mapping[str, str]) -> float:
    text = str(meta.get("start_utc", "")).strip()
    if not text:
        return 0.0
    try:
        when = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise BiroInputError(f"meta start_utc {text!r} is not ISO 8601") from exc
    if when.tzinfo is None:
        when = when.replace(tzinfo=_dt.UTC)
    return when.timestamp()


def ride_to_messages(
    ride: Mapping[str, np.ndarray], meta: Mapping[str, str] | None = None, codec: Codec | None = None
) -> list[can.Message]:
    """Frames of a ride at the DBC rates, sorted by time (see write_ride_log)."""
    codec = codec or Codec()
    meta = dict(meta or {})
    if "t_s" not in ride:
        raise BiroInputError("ride has no 't_s' column")
    t = np.asarray(ride["t_s"], dtype=np.float64).reshape(-1)
    n = t.shape[0]
    if n == 0 or not np.all(np.isfinite(t)):
        raise BiroInputError("ride 't_s' is empty or not finite")
    if np.any(np.diff(t) < 0):
        raise BiroInputError("ride 't_s' goes backwards")
    for req in ("speed_mps", "battery_voltage_v", "battery_current_a"):
        if req not in ride:
            raise BiroInputError(f"ride has no {req!r} column")
    base = _start_epoch(meta)
    t0, t1 = float(t[0]), float(t[-1])

    def col(name: str, tq: np.ndarray) -> np.ndarray | None:
        arr = _ride_array(ride, name, n)
        return None if arr is None else _interp_finite(t, arr, tq)

    def times(message: str) -> np.ndarray:
        cyc = codec.messages[message].cycle_s
        k = np.arange(int(math.floor((t1 - t0) / cyc + 1e-9)) + 1)
        return t0 + k * cyc + PHASE_S.get(message, 0.0)

    plans: list[tuple[str, np.ndarray, dict[str, np.ndarray]]] = []
    # CAN_Motor
    tm = times("BMS_PACK")
    plans.append(
        (
            "BMS_PACK",
            tm,
            {
                "PackVoltage": col("battery_voltage_v", tm),
                "PackCurrent": col("battery_current_a", tm),
                "PackSoc": col("soc_pct", tm),
            },
        )
    )
    for side in ("L", "R"):
        ts = times(f"MOTOR_{side}")
        speed = col("speed_mps", ts)
        torque = col("wheel_torque_nm", ts)
        current = col("motor_current_a", ts)
        plans.append(
            (
                f"MOTOR_{side}",
                ts,
                {
                    f"MotorSpeed{side}": speed / WHEEL_RADIUS_M,
                    f"MotorTorque{side}": None if torque is None else 0.5 * torque,
                    f"MotorCurrent{side}": None if current is None else 0.5 * current,
                },
            )
        )
    tp = times("PEDALS")
    plans.append(("PEDALS", tp, {"AccelPedal": col("accel_pedal", tp), "BrakePedal": col("brake_pedal", tp)}))
    # CAN_Comfort
    te = times("ENV_BME280")
    plans.append(
        ("ENV_BME280", te, {"AmbientPressure": col("pressure_pa", te), "AmbientTemp": col("ambient_temp_c", te)})
    )
    tg = times("GNSS_POS")
    plans.append(("GNSS_POS", tg, {"GnssLatitude": col("lat_deg", tg), "GnssLongitude": col("lon_deg", tg)}))
    ts_ = times("GNSS_STAT")
    heading = _ride_array(ride, "heading_deg", n)
    course = None
    if heading is not None:
        # interpolate the unwrapped angle so 359 deg -> 1 deg does not pass through 180 deg
        h = heading.copy()
        fin = np.isfinite(h)
        h[fin] = np.degrees(np.unwrap(np.radians(h[fin])))
        course = np.mod(_interp_finite(t, h, ts_), 360.0)
        course = np.where(course >= 359.995, 0.0, course)
    gnss_speed = col("speed_mps", ts_)
    if col("lat_deg", ts_) is None:
        gnss_speed = None  # no GNSS in this ride at all
    plans.append(
        (
            "GNSS_STAT",
            ts_,
            {
                "GnssAltitude": col("gnss_alt_m", ts_),
                "GnssPdop": col("pdop", ts_),
                "GnssCourse": course,
                "GnssGroundSpeed": gnss_speed,
            },
        )
    )
    crew = _meta_float(meta, "crew_mass_kg")
    rental_id = _meta_float(meta, "ride_id")
    occupants = _meta_float(meta, "occupants")
    if math.isfinite(crew) or math.isfinite(rental_id) or math.isfinite(occupants):
        tr = times("RENTAL")
        k = tr.shape[0]
        if math.isfinite(rental_id) and not (0 <= rental_id <= 16777214 and rental_id.is_integer()):
            rental_id = math.nan  # a non-numeric ride id cannot travel in 24 bits
        plans.append(
            (
                "RENTAL",
                tr,
                {
                    "RentalId": np.full(k, rental_id),
                    "Occupants": np.full(k, occupants),
                    "CrewMass": np.full(k, crew),
                },
            )
        )

    frames: list[tuple[float, int, can.Message]] = []
    for order, (name, tq, cols) in enumerate(plans):
        present = {k: v for k, v in cols.items() if v is not None}
        if not present or not any(np.any(np.isfinite(v)) for v in present.values()):
            continue  # nothing this ride can say in that message: do not send it
        info = codec.messages[name]
        channel = BUS_CHANNEL.get(info.bus, MOTOR_CHANNEL)
        for ti, data in zip(tq, codec.pack(name, present, tq.shape[0]), strict=True):
            msg = can.Message(
                timestamp=base + float(ti),
                arbitration_id=info.frame_id,
                is_extended_id=False,
                dlc=info.dlc,
                data=data,
                channel=channel,
            )
            frames.append((float(ti), order, msg))
    frames.sort(key=lambda f: (f[0], f[1]))
    return [f[2] for f in frames]


def write_ride_log(path: str | Path, ride: dict[str, np.ndarray], meta: dict[str, str]) -> int:
    """Write a ride as a CAN log at the DBC rates; returns the frame count.

    `ride` holds telemetry columns (contract §1: t_s, speed_mps, battery_voltage_v,
    battery_current_a [positive discharging], soc_pct, pressure_pa, ambient_temp_c, lat_deg,
    lon_deg, gnss_alt_m, pdop, heading_deg, accel_pedal, brake_pedal) and optionally
    wheel_torque_nm (total at the wheels) and motor_current_a (total DC into both inverters);
    they are interpolated to each frame time. Wheel speed = speed_mps / 0.2526 m, and torque
    and current are split equally left/right. A signal the ride lacks is sent as its
    not-available value; a message with no signal at all is not sent. `meta` gives
    crew_mass_kg, ride_id (integer) and occupants for RENTAL (0x44), and start_utc for the
    absolute timestamps (else they start at the ride's t_s). The format follows the suffix:
    .log (candump -L), .asc, .blf (python-can writers).
    """
    path = Path(path)
    msgs = ride_to_messages(ride, meta)
    suffix = path.suffix.lower()
    if suffix not in (".log", ".asc", ".blf"):
        raise BiroInputError(f"{path}: unsupported CAN log suffix {suffix!r} (use .log, .asc or .blf)")
    try:
        writer = can.Logger(str(path))
    except OSError as exc:
        raise BiroInputError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    try:
        for msg in msgs:
            writer.on_message_received(msg)
    finally:
        writer.stop()
    return len(msgs)


# ---- log -> frames ------------------------------------------------------------------------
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
        suffixes = [s.lower() for s in self.path.suffixes]
        self.kind = suffixes[-2] if suffixes[-1:] == [".gz"] and len(suffixes) > 1 else (suffixes[-1:] or [""])[0]
        if self.kind not in (".log", ".asc", ".blf"):
            raise BiroInputError(f"{self.path}: unsupported CAN log type {self.kind!r} (use .log, .asc or .blf)")

    def __iter__(self) -> Iterator[tuple[int, can.Message]]:
        if self.kind == ".log":
            yield from self._candump()
        else:
            yield from self._python_can()

    def _candump(self) -> Iterator[tuple[int, can.Message]]:
        import gzip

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
                        self.issues.append(LogIssue(line_no, "line", text[:60], f"unparsable candump line: {exc}"))
                        continue
                    yield line_no, msg
        except (OSError, EOFError) as exc:  # truncated gzip, unreadable file
            self.issues.append(LogIssue(0, "file", str(self.path), f"read error: {exc}"))

    def _python_can(self) -> Iterator[tuple[int, can.Message]]:
        count = 0
        try:
            kw = {"relative_timestamp": False} if self.kind == ".asc" else {}
            reader = can.LogReader(str(self.path), **kw)
        except Exception as exc:  # noqa: BLE001 - python-can raises many types for bad headers
            self.issues.append(LogIssue(1, "file", str(self.path), f"cannot open: {exc}"))
            return
        try:
            for msg in reader:
                count += 1
                yield count, msg
        except Exception as exc:  # noqa: BLE001 - parse errors differ per format
            self.issues.append(
                LogIssue(count + 1, "frame", "", f"log ends in a parse error after frame {count}: "
                         f"{type(exc).__name__}: {exc}")
            )
        finally:
            try:
                reader.stop()
            except Exception:  # noqa: BLE001 - closing a truncated file may fail again
                pass


# ---- frames -> telemetry ---------------------------------------------------------------------
# telemetry column <- (signal names, combination)
_COLUMNS: dict[str, tuple[tuple[str, ...], str]] = {
    "speed_mps": (("MotorSpeedL", "MotorSpeedR"), "speed"),
    "battery_voltage_v": (("PackVoltage",), "one"),
    "battery_current_a": (("PackCurrent",), "one"),
    "soc_pct": (("PackSoc",), "one"),
    "pressure_pa": (("AmbientPressure",), "one"),
    "ambient_temp_c": (("AmbientTemp",), "one"),
    "lat_deg": (("GnssLatitude",), "one"),
    "lon_deg": (("GnssLongitude",), "one"),
    "gnss_alt_m": (("GnssAltitude",), "one"),
    "pdop": (("GnssPdop",), "one"),
    "heading_deg": (("GnssCourse",), "one"),
    "accel_pedal": (("AccelPedal",), "one"),
    "brake_pedal": (("BrakePedal",), "one"),
    "wheel_torque_nm": (("MotorTorqueL", "MotorTorqueR"), "sum"),
    "motor_current_a": (("MotorCurrentL", "MotorCurrentR"), "sum"),
    "humidity_pct": (("AmbientHumidity",), "one"),
    "battery_temp_max_c": (("BatteryTempMax",), "one"),
    "battery_temp_min_c": (("BatteryTempMin",), "one"),
    "inverter_temp_left_c": (("InverterTempL",), "one"),
    "inverter_temp_right_c": (("InverterTempR",), "one"),
}
_REQUIRED = ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")


def _hold(ts: np.ndarray, vs: np.ndarray, grid: np.ndarray, window: float, timeout: float) -> np.ndarray:
    """Sample-and-hold: the latest value stamped before grid + window, NaN when older than timeout."""
    if ts.size == 0:
        return np.full(grid.shape, np.nan)
    idx = np.searchsorted(ts, grid + window, side="right") - 1
    out = np.full(grid.shape, np.nan)
    ok = idx >= 0
    out[ok] = vs[idx[ok]]
    age = np.where(ok, grid - ts[np.maximum(idx, 0)], np.inf)
    out[age > timeout] = np.nan
    return out


def telemetry_from_frames(
    frames: Iterable[tuple[int, can.Message]],
    source: str = "<frames>",
    codec: Codec | None = None,
    earlier_issues: list[LogIssue] | None = None,
):
    """Decode frames into a biro_core.telemetry.Telemetry on the BMS_PACK (20 ms) grid.

    Slower signals are held until their message times out (then NaN). Every bad frame,
    out-of-range value and clock jump is an issue (line, column, value, reason); good frames
    around them are kept.
    """
    from biro_can_bridge.receiver import Receiver  # the same per-frame logic as live decoding
    from biro_core.telemetry import RowIssue, telemetry_from_columns

    codec = codec or Codec()
    rx = Receiver(codec)
    per_msg: dict[str, tuple[list[float], list[tuple[float, ...]]]] = {m: ([], []) for m in codec.messages}
    master_t: list[float] = []
    master_line: list[int] = []
    first_raw: float | None = None
    issues: list[RowIssue] = []
    unknown: dict[int, list[int]] = {}
    for line, msg in frames:
        sample = rx.feed(msg)
        for ev in rx.take_events() if rx.events else ():
            if ev.kind == "unknown_id":
                rec = unknown.setdefault(ev.frame_id or 0, [line, 0])
                rec[1] += 1
            else:
                issues.append(RowIssue(line, ev.what, ev.value, ev.reason))
        if sample is None:
            continue
        if first_raw is None:
            first_raw = sample.raw_time
        rec = per_msg[sample.message]
        rec[0].append(sample.bus_time)
        rec[1].append(tuple(sample.signals.values()))  # in the DBC's signal order
        if sample.message == MASTER_MESSAGE:
            master_t.append(sample.bus_time)
            master_line.append(line)
    for fid, (line, count) in sorted(unknown.items()):
        issues.append(RowIssue(line, "frame", f"0x{fid:X}", f"unknown id, {count} frame(s), ignored"))
    for li in earlier_issues or []:
        issues.append(RowIssue(li.line, li.what, li.value, li.reason))
    if not master_t:
        detail = f"; first problem: {issues[0]}" if issues else ""
        raise BiroInputError(f"{source}: no decodable {MASTER_MESSAGE} (0x130) frames, not a Biro ride{detail}")
    grid = np.asarray(master_t)
    timeouts = default_timeouts(codec)
    window = 0.5 * codec.messages[MASTER_MESSAGE].cycle_s
    held: dict[str, np.ndarray] = {}
    series: dict[str, np.ndarray] = {}
    for msg_name, (ts, rows) in per_msg.items():
        sigs = codec.messages[msg_name].signals
        ts_arr = np.asarray(ts, dtype=np.float64)
        vals = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(sigs))
        for j, sig in enumerate(sigs):
            series[sig.name] = vals[:, j]
            held[sig.name] = _hold(ts_arr, vals[:, j], grid, window, timeouts.get(msg_name, math.inf))
    cols: dict[str, np.ndarray] = {"t_s": grid - grid[0]}
    for col, (sigs, how) in _COLUMNS.items():
        arrs = [held[s] for s in sigs]
        if how == "one":
            val = arrs[0]
        elif how == "sum":
            val = arrs[0] + arrs[1]
        else:  # speed: mean wheel speed x radius, the magnitude along the direction of travel
            with np.errstate(invalid="ignore"):
                both = np.vstack(arrs)
                cnt = np.sum(np.isfinite(both), axis=0)
                mean = np.where(cnt > 0, np.nansum(both, axis=0) / np.maximum(cnt, 1), np.nan)
            val = np.abs(mean) * WHEEL_RADIUS_M
        if col in _REQUIRED or np.any(np.isfinite(val)):
            cols[col] = val
    meta: dict[str, str] = {"biro-telemetry": "1", "vehicle": "biro", "source_log": source}
    for key, sig, fmt in (("crew_mass_kg", "CrewMass", "{:g}"), ("ride_id", "RentalId", "{:d}"),
                          ("occupants", "Occupants", "{:d}")):
        vs = series[sig]
        vs = vs[np.isfinite(vs)]
        if vs.size:
            meta[key] = fmt.format(int(vs[0]) if fmt == "{:d}" else float(vs[0]))
    if first_raw is not None and first_raw > 1e9:
        first_master_raw = first_raw + (grid[0] - rx.first_bus_time)
        meta["start_utc"] = _dt.datetime.fromtimestamp(first_master_raw, _dt.UTC).isoformat(
            timespec="milliseconds").replace("+00:00", "Z")
    tel = telemetry_from_columns(cols, meta, source=source, line_numbers=master_line, issues=issues)
    if len(tel) == 0:
        raise BiroInputError(f"{source}: no usable rows ({len(tel.issues)} problem(s) reported); "
                             f"first: {tel.issues[0] if tel.issues else 'none'}")
    return tel


def read_log_telemetry(path: str | Path):
    """Decode a candump .log / .asc / .blf Biro log into a biro_core.telemetry.Telemetry:
    contract columns on the 20 ms BMS_PACK frames, slower signals held; `issues` lists each
    bad line or frame, range error and clock jump (line, column, value, reason)."""
    frames = LogFrames(path)
    collected = list(frames)  # read to the end first, so the reader's own issues are known
    return telemetry_from_frames(collected, source=str(frames.path), earlier_issues=frames.issues)


def quantize_columns(columns: Mapping[str, np.ndarray], codec: Codec | None = None) -> dict[str, np.ndarray]:
    """The ride's columns as they would read back from the bus (DBC scales, clipping; NaN kept),
    without the resampling: how the simulator gives its telemetry CAN-realistic quantization."""
    codec = codec or Codec()
    out = {k: np.asarray(v, dtype=np.float64).copy() for k, v in columns.items()}
    single = {c: sigs[0] for c, (sigs, how) in _COLUMNS.items() if how == "one"}
    for col, arr in out.items():
        if col in single:
            out[col] = codec.quantize(single[col], arr)
    if "speed_mps" in out:
        out["speed_mps"] = np.abs(codec.quantize("MotorSpeedL", out["speed_mps"] / WHEEL_RADIUS_M)) * WHEEL_RADIUS_M
    for col, sig in (("wheel_torque_nm", "MotorTorqueL"), ("motor_current_a", "MotorCurrentL")):
        if col in out:
            out[col] = 2.0 * codec.quantize(sig, 0.5 * out[col])
    if "heading_deg" in out:
        h = np.mod(out["heading_deg"], 360.0)
        out["heading_deg"] = np.mod(codec.quantize("GnssCourse", np.where(h >= 359.995, 0.0, h)), 360.0)
    return out
