"""Bags written by bagio: readable by rosbags AnyReader, rosidl type hashes, ride splitting,
crash safety (a real kill -9 of the writing process) and repair of a truncated file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from biro_bringup.bagio import GRAPH_TOPICS, RecorderConfig, RideRecorder, read_messages, repair_mcap, typestore

T0 = 1_700_000_000.0


def _motor(t: float, v: float) -> bytes:
    ts = typestore()
    M = ts.types["biro_interfaces/msg/MotorState"]
    H = ts.types["std_msgs/msg/Header"]
    T = ts.types["builtin_interfaces/msg/Time"]
    m = M(header=H(stamp=T(sec=int(t), nanosec=round((t % 1) * 1e9)), frame_id="motor"),
          wheel_speed_left_radps=v / 0.2526, wheel_speed_right_radps=v / 0.2526, vehicle_speed_mps=v,
          motor_current_left_a=12.5, motor_current_right_a=-3.0, motor_torque_left_nm=40.0,
          motor_torque_right_nm=-10.0, inverter_temp_left_k=310.0, inverter_temp_right_k=311.0,
          accel_pedal=0.25, brake_pedal=0.0)
    return ts.serialize_cdr(m, "biro_interfaces/msg/MotorState")


def test_own_type_hashes_equal_rosidl() -> None:
    share = Path(sys.prefix) / "share" / "biro_interfaces" / "msg"
    if not share.is_dir():
        pytest.skip("biro_interfaces not built into this venv: run `make setup`")
    ts = typestore()
    for name in ("MotorState", "GnssStatus", "RentalInfo", "ElevationEstimate", "EnergyEstimate"):
        hashes = json.loads((share / f"{name}.json").read_text())["type_hashes"]
        want = next(h["hash_string"] for h in hashes if h["type_name"] == f"biro_interfaces/msg/{name}")
        assert ts.hash_rihs01(f"biro_interfaces/msg/{name}") == want


def test_every_graph_topic_type_is_known() -> None:
    assert set(GRAPH_TOPICS.values()) <= set(typestore().types)


def test_rides_split_at_parking_with_preroll(tmp_path: Path) -> None:
    rec = RideRecorder(RecorderConfig(tmp_path, park_speed_mps=0.1, park_time_s=2.0, flush_interval_s=60,
                                      preroll_s=1.0), log=lambda t: None)
    # 0-2 s driving, 2-8 s standing (parked after 2 s still), 8-10 s driving again; 50 Hz.
    for i in range(500):
        t = T0 + i * 0.02
        v = 0.0 if 100 <= i < 400 else 4.0
        rec.on_message("/biro/motor", "biro_interfaces/msg/MotorState", _motor(t, v), int(t * 1e9),
                       speed_mps=v, header_ns=int(t * 1e9))
    rec.close()
    assert len(rec.bags) == 2
    with AnyReader([rec.bags[0]], default_typestore=typestore()) as r:
        assert r.message_count == 100 + 100  # driving + the 2 s standing before the split
    with AnyReader([rec.bags[1]], default_typestore=typestore()) as r:
        assert r.message_count == 50 + 100  # 1 s pre-roll + driving
        first = next(r.messages())
        assert first[1] == int((T0 + 350 * 0.02) * 1e9)
    msgs = list(read_messages(rec.bags[1]))
    m = msgs[-1][3]
    assert (m.vehicle_speed_mps, m.motor_current_right_a, m.accel_pedal) == (4.0, -3.0, 0.25)
    assert m.header.frame_id == "motor"


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_bringup_bagio import _motor, T0
    from biro_bringup.bagio import RideRecorder, RecorderConfig
    rec = RideRecorder(RecorderConfig(Path({out!r}), flush_interval_s=0.2), log=lambda t: None)
    i = 0
    while True:
        t = T0 + i * 0.02
        rec.on_message("/biro/motor", "biro_interfaces/msg/MotorState", _motor(t, 3.0), int(t * 1e9),
                       speed_mps=3.0, header_ns=int(t * 1e9))
        i += 1
        if i % 10 == 0:
            print(i, flush=True)
        time.sleep(0.002)
""")


@pytest.mark.timeout(60)
def test_bag_readable_after_kill_9(tmp_path: Path) -> None:
    out = tmp_path / "rides"
    p = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT.format(tests=str(Path(__file__).parent), out=str(out))],
                         stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        written = 0
        while written < 600 and time.monotonic() < deadline:
            written = int(p.stdout.readline() or 0)
        assert written >= 600, "writer too slow"
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    bags = list(out.iterdir())
    assert len(bags) == 1 and (bags[0] / "metadata.yaml").is_file()
    with AnyReader(bags, default_typestore=typestore()) as r:
        n = r.message_count
        msgs = list(r.messages())
        assert len(msgs) == n
        assert [c.msgtype for c in r.connections] == ["biro_interfaces/msg/MotorState"]
        times = [t for _, t, _ in msgs]
        # Contiguous from the start, nothing garbled; at most the last 0.2 s flush period (+ writes
        # in flight) missing.
        assert times == [int((T0 + i * 0.02) * 1e9) for i in range(len(times))]
        assert len(times) >= written - 200
        assert r.deserialize(msgs[-1][2], msgs[-1][0].msgtype).vehicle_speed_mps == 3.0


def test_bag_time_is_ride_time_for_all_topics(tmp_path: Path) -> None:
    """A 20x replay: messages arrive 20x faster than their bus stamps advance; diagnostics carry
    wall-clock time. The bag must span the ride's bus time, diagnostics placed on the ride clock."""
    rec = RideRecorder(RecorderConfig(tmp_path, flush_interval_s=60), log=lambda t: None)
    wall0 = 1_800_000_000 * 10**9
    diag = b"\x00\x01\x00\x00" + bytes(40)
    rec.on_message("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", diag, wall0, header_ns=wall0)  # held
    for i in range(100):
        t_bus = int((T0 + i * 0.02) * 1e9)
        rec.on_message("/biro/motor", "biro_interfaces/msg/MotorState", _motor(T0 + i * 0.02, 3.0),
                       wall0 + i * 1_000_000, speed_mps=3.0, header_ns=t_bus)
        if i == 50:
            rec.on_message("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", diag, wall0 + i * 10**6,
                           header_ns=wall0 + i * 10**6)
    rec.close()
    with AnyReader(rec.bags, default_typestore=typestore()) as r:
        got = [(c.topic, t) for c, t, _ in r.messages()]
        assert r.duration == int(99 * 0.02 * 1e9) + 1
    diag_times = [t for topic, t in got if topic == "/diagnostics"]
    assert diag_times == [int(T0 * 1e9), int((T0 + 50 * 0.02) * 1e9)]


def test_unclosed_bag_with_out_of_order_stamps_is_readable(tmp_path: Path) -> None:
    """Streams arrive a few ms out of order; a bag cut before close (no index) must still read."""
    rec = RideRecorder(RecorderConfig(tmp_path, flush_interval_s=0.0), log=lambda t: None)
    for i in range(40):
        t = T0 + i * 0.02 + (0.005 if i % 2 else 0.0) - (0.012 if i % 3 == 0 else 0.0)
        rec.on_message("/biro/motor", "biro_interfaces/msg/MotorState", _motor(t, 2.0), 0, speed_mps=2.0,
                       header_ns=int(t * 1e9))
    # no close(): what a kill -9 leaves
    with AnyReader(rec.bags, default_typestore=typestore()) as r:
        msgs = list(r.messages())
        times = [t for _, t, _ in msgs]
        stamps = [r.deserialize(raw, c.msgtype).header.stamp for c, _, raw in msgs]
    assert len(msgs) == 40 and times == sorted(times)
    got = [s.sec * 10**9 + s.nanosec for s in stamps][:3]
    want = [(T0 - 0.012) * 1e9, (T0 + 0.025) * 1e9, (T0 + 0.04) * 1e9]  # message stamps untouched
    assert all(abs(g - w) < 1e3 for g, w in zip(got, want, strict=True))


def test_repair_truncated_mcap(tmp_path: Path) -> None:
    rec = RideRecorder(RecorderConfig(tmp_path, flush_interval_s=0.0), log=lambda t: None)
    for i in range(50):
        t = T0 + i * 0.02
        rec.on_message("/biro/motor", "biro_interfaces/msg/MotorState", _motor(t, 2.0), int(t * 1e9), speed_mps=2.0,
                       header_ns=int(t * 1e9))
    bag = rec.bags[0]
    mcap = next(bag.glob("*.mcap"))
    size = mcap.stat().st_size
    # Simulate power loss in the middle of a chunk write (each message is its own ~0.2 kB chunk
    # here): the end, the last chunk index and part of the last chunk are gone.
    with mcap.open("r+b") as f:
        f.truncate(size - 300)
    with pytest.raises(Exception):  # noqa: B017 - rosbags raises its own ReaderError
        with AnyReader([bag], default_typestore=typestore()) as r:
            list(r.messages())
    dropped = repair_mcap(mcap)
    assert dropped > 0
    with AnyReader([bag], default_typestore=typestore()) as r:
        times = [t for _, t, _ in r.messages()]
    assert 45 <= len(times) <= 49
    assert times == [int((T0 + i * 0.02) * 1e9) for i in range(len(times))]
    assert repair_mcap(mcap) == 0
