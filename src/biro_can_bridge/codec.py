"""The Biro CAN codec: frames <-> physical signals with the project DBC (pure, no ROS).

Why our own layer over cantools: cantools `decode` does no range check and knows nothing of
the DBC's "not available" raw values, DLC mistakes or message timeouts. Here every decoded
signal is either a checked physical value in the DBC's unit or NaN (not available or out of
range, with the reason reported), and a wrong-length or unknown frame is reported, never decoded.

Signs (see biro.dbc): wheel speed positive forward; motor DC current positive driving,
negative recuperating; wheel torque positive propelling; pack current **positive when the
battery discharges** (as the telemetry CSV; the ROS node flips it for sensor_msgs/BatteryState).

The rest of the bus side, one job per module: `timeouts` (message staleness), `synthesis` (a ride
-> frames, `write_ride_log`), `logs` (candump/ASC/BLF files -> frames), `telemetry` (frames ->
contract telemetry, `read_log_telemetry`), `receiver` (live decoding), `convert` (-> ROS fields).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import numpy as np

from biro_core.errors import BiroInputError
from biro_core.profile import load_profile

DBC_PATH = Path(__file__).with_name("biro.dbc")
# The DBC's wheel speeds are rad/s at the wheel; m/s along the road needs the Biro's dynamic wheel
# radius, which only its profile states (paper Table 2).
WHEEL_RADIUS_M: float = float(load_profile("biro").vehicle["wheel_radius_m"])
MOTOR_CHANNEL = "can0"  # CAN_Motor
COMFORT_CHANNEL = "can1"  # CAN_Comfort
BUS_CHANNEL = {"CAN_Motor": MOTOR_CHANNEL, "CAN_Comfort": COMFORT_CHANNEL}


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
