"""Fields of a serialized (CDR) ROS message read straight from its bytes, without deserializing it.

Why: a node that takes ~180 messages a second and needs a few numbers of each spends more CPU turning
them into Python objects (rclpy's deserialize_message: a C -> Python conversion of every field, the
header, its strings and arrays) than on anything else it does with them (docs/performance.md). A raw
subscription (`create_subscription(..., raw=True)`) hands the callback the message's CDR bytes, and a
`Layout` reads the header stamp and the fixed-size fields after it with one `struct.unpack_from`.

What a Layout assumes (and checks, else `read` returns None and the caller deserializes in full:
`Layout.decode`): little-endian plain CDR (XCDR1, the encapsulation ROS 2 Jazzy writes), a message that
starts with a std_msgs/Header (stamp: int32 sec, uint32 nanosec; frame_id: a string), then the
layout's fixed-size fields in their .msg order, then its variable-size `tail` fields (sequences and
strings, only walked to check the size). The check is of the form, not of the type (that is the
middleware's: a subscription only matches publishers of its type). Offsets are aligned to each field's
size, counted from the end of the 4-byte encapsulation header, as CDR does; the frame_id's length moves
them (the tests vary it).
"""

from __future__ import annotations

import struct
from collections import namedtuple
from collections.abc import Sequence
from typing import Any

ENCAPSULATION = 4  # bytes: representation id (0x0001 = CDR little-endian) and options
_HEAD = struct.Struct("<iII")  # header.stamp.sec, .nanosec, the frame_id's length (with its NUL)
_U32 = struct.Struct("<I")
_SIZES = {"d": 8, "f": 4, "q": 8, "Q": 8, "i": 4, "I": 4, "h": 2, "H": 2, "b": 1, "B": 1, "?": 1}
_TAIL_ITEM = {"float32[]": 4, "string": 1}  # element size (a string: its bytes, with the NUL, after its length)


def _pad(pos: int, size: int) -> int:
    """Bytes to skip from buffer offset `pos` to the alignment of a `size`-byte primitive (CDR: relative to
    the end of the encapsulation header)."""
    return -(pos - ENCAPSULATION) % size


class Layout:
    """How to read one message type: `fields` are (name, struct code) of its fixed-size fields after the
    header, in order; `tail` (name, kind) of its variable-size fields after those ('float32[]', 'string').

    `read(raw)` gives a namedtuple of `t` (the header stamp in seconds, as biro_core.rostime.stamp_to_s)
    and every field, or None when the bytes are not what the layout expects."""

    def __init__(self, msg_type: str, fields: Sequence[tuple[str, str]],
                 tail: Sequence[tuple[str, str]] = ()) -> None:
        self.msg_type = msg_type  # 'pkg/msg/Name'
        self.names = tuple(n for n, _ in fields)
        self.codes = tuple(c for _, c in fields)
        self.tail_names = tuple(n for n, _ in tail)
        self.tail = tuple(k for _, k in tail)
        for kind in self.tail:
            if kind not in _TAIL_ITEM:
                raise ValueError(f"{msg_type}: unknown tail field kind {kind!r}")
        # where the fields lie depends on where the frame_id ends, modulo 8 (the widest alignment): one struct
        # (with its pads) per residue, and where it starts
        self._blocks = [self._compile(r) for r in range(8)]
        self.Fields = namedtuple(msg_type.rsplit("/", 1)[-1] + "Fields", ("t", *self.names))
        self._class: Any = None

    def _compile(self, residue: int) -> tuple[int, struct.Struct]:
        """(pad before the first field, the struct of the fields) for fields that follow an offset whose
        distance from the encapsulation's end is `residue` modulo 8."""
        first = -residue % _SIZES[self.codes[0]]
        fmt, pos = "<", residue + first
        for code in self.codes:
            pad = -pos % _SIZES[code]
            fmt += f"{pad}x{code}" if pad else code
            pos += pad + _SIZES[code]
        return first, struct.Struct(fmt)

    def read(self, raw: bytes) -> Any:
        """The stamp and fixed fields of a serialized message, or None (not little-endian CDR of this layout)."""
        size = len(raw)
        if size < 17 or raw[0] != 0 or raw[1] != 1:
            return None
        sec, nsec, n = _HEAD.unpack_from(raw, ENCAPSULATION)
        pos = 16 + n
        first, block = self._blocks[(pos - ENCAPSULATION) % 8]
        pos += first
        end = pos + block.size
        if n < 1 or end > size:
            return None
        if self.tail:
            end = self._skip_tail(raw, end)
            if end is None:
                return None
        if end != size:
            return None
        return self.Fields(float(sec) + float(nsec) * 1e-9, *block.unpack_from(raw, pos))

    def _skip_tail(self, raw: bytes, pos: int) -> int | None:
        """The offset after the variable-size fields that start at `pos` (None: they overrun the bytes)."""
        size = len(raw)
        for kind in self.tail:
            pos += _pad(pos, 4)
            if pos + 4 > size:
                return None
            count = _U32.unpack_from(raw, pos)[0]
            pos += 4
            pos += count * _TAIL_ITEM[kind]  # 4-byte elements follow the 4-byte count aligned
            if pos > size:
                return None
        return pos

    def from_message(self, msg: Any) -> Any:
        """The same namedtuple from a message object (a fallback decode, or an in-process caller)."""
        st = msg.header.stamp
        return self.Fields(float(st.sec) + float(st.nanosec) * 1e-9, *(getattr(msg, n) for n in self.names))

    def msg_class(self) -> Any:
        """The generated rclpy class of the message type (imported at first use)."""
        if self._class is None:
            import importlib

            pkg, kind, name = self.msg_type.split("/")
            self._class = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
        return self._class

    def decode(self, raw: bytes) -> Any:
        """`read`, and when the bytes are not of the expected form, rclpy's full deserialization; None when
        even that fails (bad input never crashes a node)."""
        got = self.read(raw)
        if got is not None:
            return got
        from rclpy.serialization import deserialize_message

        try:
            return self.from_message(deserialize_message(raw, self.msg_class()))
        except Exception:  # noqa: BLE001 - garbled bytes
            return None


_D = "d"
MOTOR_STATE = Layout("biro_interfaces/msg/MotorState", [
    ("wheel_speed_left_radps", _D), ("wheel_speed_right_radps", _D), ("vehicle_speed_mps", _D),
    ("motor_current_left_a", _D), ("motor_current_right_a", _D), ("motor_torque_left_nm", _D),
    ("motor_torque_right_nm", _D), ("inverter_temp_left_k", _D), ("inverter_temp_right_k", _D),
    ("accel_pedal", _D), ("brake_pedal", _D)])
BATTERY_STATE = Layout("sensor_msgs/msg/BatteryState", [
    ("voltage", "f"), ("temperature", "f"), ("current", "f"), ("charge", "f"), ("capacity", "f"),
    ("design_capacity", "f"), ("percentage", "f"), ("power_supply_status", "B"), ("power_supply_health", "B"),
    ("power_supply_technology", "B"), ("present", "?")],
    tail=(("cell_voltage", "float32[]"), ("cell_temperature", "float32[]"), ("location", "string"),
          ("serial_number", "string")))
ELEVATION_ESTIMATE = Layout("biro_interfaces/msg/ElevationEstimate", [
    ("distance_m", _D), ("altitude_m", _D), ("altitude_std_m", _D), ("slope", _D), ("slope_std", _D),
    ("sources", "B")])
TEMPERATURE = Layout("sensor_msgs/msg/Temperature", [("temperature", _D), ("variance", _D)])
FLUID_PRESSURE = Layout("sensor_msgs/msg/FluidPressure", [("fluid_pressure", _D), ("variance", _D)])
GNSS_STATUS = Layout("biro_interfaces/msg/GnssStatus", [
    ("pdop", _D), ("course_rad", _D), ("ground_speed_mps", _D), ("satellites", "B")])
RENTAL_INFO = Layout("biro_interfaces/msg/RentalInfo", [
    ("rental_id", "I"), ("occupants", "B"), ("crew_mass_kg", _D)])


def motor_stamp_speed(raw: bytes) -> tuple[float, float] | None:
    """(bus time s, vehicle_speed_mps) of a serialized MotorState (full deserialization when the bytes are
    not of the expected form), or None when they cannot be decoded at all."""
    m = MOTOR_STATE.decode(raw)
    return None if m is None else (m.t, m.vehicle_speed_mps)
