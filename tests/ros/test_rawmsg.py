"""biro_ros.rawmsg against rclpy's own (de)serialization: every field of every layout, on messages with
random values, frame_ids of every length mod 8 (they move the alignment of what follows), NaN and
infinities, random tails (BatteryState's arrays and strings); and what is not of the layout's form is
refused (None), so the nodes fall back to the full deserialization."""

from __future__ import annotations

import math
import random
import string

import pytest

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from biro_ros import rawmsg  # noqa: E402

LAYOUTS = [rawmsg.MOTOR_STATE, rawmsg.BATTERY_STATE, rawmsg.ELEVATION_ESTIMATE, rawmsg.TEMPERATURE,
           rawmsg.FLUID_PRESSURE, rawmsg.GNSS_STATUS, rawmsg.RENTAL_INFO]
# rosidl field type -> (struct code, tail kind) as the layouts must name them
ROSIDL = {"double": ("d", None), "float": ("f", None), "uint8": ("B", None), "uint32": ("I", None),
          "boolean": ("?", None), "sequence<float>": (None, "float32[]"), "string": (None, "string")}
SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e308]


def _value(rng: random.Random, rosidl: str) -> object:
    if rosidl in ("double", "float"):
        if rng.random() < 0.2:
            return rng.choice(SPECIAL[:5])
        x = rng.uniform(-1e4, 1e4) if rng.random() < 0.7 else rng.choice(SPECIAL)
        if rosidl == "float" and math.isfinite(x) and abs(x) > 3e38:
            x = 1e30  # a float32 field refuses what it cannot hold
        return x
    if rosidl == "uint8":
        return rng.randrange(256)
    if rosidl == "uint32":
        return rng.randrange(2**32)
    if rosidl == "boolean":
        return rng.random() < 0.5
    if rosidl == "sequence<float>":
        return [rng.uniform(-10, 10) for _ in range(rng.randrange(0, 7))]
    if rosidl == "string":
        return "".join(rng.choice(string.ascii_letters) for _ in range(rng.randrange(0, 13)))
    raise AssertionError(rosidl)


def _random_message(layout: rawmsg.Layout, rng: random.Random, frame_len: int) -> object:
    cls = layout.msg_class()
    msg = cls()
    msg.header.stamp.sec = rng.randrange(2**31)
    msg.header.stamp.nanosec = rng.randrange(10**9)
    msg.header.frame_id = "f" * frame_len
    for name, rosidl in cls.get_fields_and_field_types().items():
        if name != "header":
            setattr(msg, name, _value(rng, rosidl))
    return msg


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b and type(a) is type(b)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.msg_type)
def test_layout_names_the_message_definition(layout: rawmsg.Layout) -> None:
    """The layout's fields are the .msg's, in order, with their types (a changed message breaks this)."""
    fields = dict(layout.msg_class().get_fields_and_field_types())
    assert next(iter(fields)) == "header" and fields.pop("header") == "std_msgs/Header"
    names = list(fields)
    fixed = names[:len(layout.names)]
    assert tuple(fixed) == layout.names
    assert tuple(ROSIDL[fields[n]][0] for n in fixed) == layout.codes
    assert tuple(names[len(fixed):]) == layout.tail_names
    assert tuple(ROSIDL[fields[n]][1] for n in names[len(fixed):]) == layout.tail


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.msg_type)
def test_read_matches_deserialize_field_by_field(layout: rawmsg.Layout) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    from biro_core.rostime import stamp_to_s

    rng = random.Random(hash(layout.msg_type) & 0xFFFF)
    cls = layout.msg_class()
    for k in range(400):
        raw = serialize_message(_random_message(layout, rng, frame_len=k % 17))
        ref = deserialize_message(raw, cls)
        got = layout.read(raw)
        assert got is not None, (layout.msg_type, k)
        assert got.t == stamp_to_s(ref.header.stamp)  # bit for bit: the nodes used stamp_to_s before
        for name in layout.names:
            assert _same(getattr(got, name), getattr(ref, name)), (layout.msg_type, k, name)
        assert all(_same(x, y) for x, y in zip(layout.decode(raw), got, strict=True))
        assert all(_same(x, y) for x, y in zip(layout.from_message(ref), got, strict=True))


def test_motor_stamp_speed() -> None:
    from rclpy.serialization import serialize_message

    from biro_interfaces.msg import MotorState

    m = MotorState(vehicle_speed_mps=7.25, wheel_speed_left_radps=1.0, brake_pedal=math.nan)
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 500_000_000
    for fid in ("", "a", "base_link", "abcdefg"):
        m.header.frame_id = fid
        assert rawmsg.motor_stamp_speed(serialize_message(m)) == (12.5, 7.25)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.msg_type)
def test_what_is_not_of_the_layout_is_refused(layout: rawmsg.Layout) -> None:
    """Truncated, over-long or big-endian-flagged bytes: read says None (never a wrong number); decode falls
    back to rclpy (None when that fails too). (Another type of the same size is not told apart: the type is
    the middleware's check, a subscription matches only publishers of its type.)"""
    from rclpy.serialization import serialize_message

    rng = random.Random(7)
    for frame_len in range(9):
        raw = serialize_message(_random_message(layout, rng, frame_len))
        assert layout.read(raw[:-1]) is None
        assert layout.read(raw + b"\0" * 8) is None
        assert layout.read(raw[:12]) is None
        assert layout.read(b"\x00\x00" + raw[2:]) is None  # CDR big-endian: not read here
        assert layout.decode(raw[:10]) is None


def test_decode_falls_back_to_rclpy_when_read_refuses() -> None:
    """A message read() refuses but rclpy can decode (here: trailing bytes rclpy ignores) still gives its
    fields through decode()."""
    from rclpy.serialization import serialize_message

    from biro_interfaces.msg import MotorState

    m = MotorState(vehicle_speed_mps=3.5)
    m.header.stamp.sec = 4
    raw = serialize_message(m) + b"\0" * 8
    assert rawmsg.MOTOR_STATE.read(raw) is None
    got = rawmsg.MOTOR_STATE.decode(raw)
    assert got is not None and (got.t, got.vehicle_speed_mps) == (4.0, 3.5)


def test_bytes_through_dds_read_as_published(ros_context, spin_until) -> None:
    """What a raw subscription really receives (through the middleware, not serialize_message) reads back
    to the published fields: padding or framing added in transport would show here."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    rng = random.Random(3)
    node = Node("rawmsg_probe", context=ros_context)
    got: dict[str, list[bytes]] = {lay.msg_type: [] for lay in LAYOUTS}
    pubs = {}
    for lay in LAYOUTS:
        topic = "rawmsg_probe/" + lay.msg_type.rsplit("/", 1)[-1].lower()
        node.create_subscription(lay.msg_class(), topic, got[lay.msg_type].append, 100, raw=True)
        pubs[lay.msg_type] = node.create_publisher(lay.msg_class(), topic, 100)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    sent: dict[str, list] = {lay.msg_type: [] for lay in LAYOUTS}
    try:
        spin_until(ex, lambda: all(p.get_subscription_count() for p in pubs.values()), 10)
        for frame_len in range(12):
            for lay in LAYOUTS:
                msg = _random_message(lay, rng, frame_len)
                sent[lay.msg_type].append(msg)
                pubs[lay.msg_type].publish(msg)
        spin_until(ex, lambda: all(len(got[k]) == len(sent[k]) for k in got), 10)
    finally:
        ex.shutdown()
        node.destroy_node()
    from rclpy.serialization import serialize_message

    for lay in LAYOUTS:
        for raw, msg in zip(got[lay.msg_type], sent[lay.msg_type], strict=True):
            r = lay.read(raw)
            assert r is not None, lay.msg_type
            ref = lay.read(serialize_message(msg))
            assert all(_same(a, b) for a, b in zip(r, ref, strict=True)), lay.msg_type

