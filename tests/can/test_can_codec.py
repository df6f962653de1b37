"""Codec: ride -> CAN log -> telemetry round trip, rates, range checks, broken logs."""

from __future__ import annotations

import collections
import math
from pathlib import Path

import numpy as np
import pytest
from can_rides import make_ride

from biro_can_bridge.codec import WHEEL_RADIUS_M, Codec
from biro_can_bridge.logs import LogFrames
from biro_can_bridge.synthesis import ride_to_messages, write_ride_log
from biro_can_bridge.telemetry import quantize_columns, read_log_telemetry
from biro_core.errors import BiroInputError

META = {"crew_mass_kg": "95.5", "ride_id": "4711", "occupants": "2", "start_utc": "2020-08-27T10:00:00Z"}

# column -> (signal giving its quantization step, hold period of its message in s)
STEP_HOLD = {
    "battery_voltage_v": (0.01, 0.0),
    "battery_current_a": (0.1, 0.0),
    "soc_pct": (0.01, 0.0),
    "pressure_pa": (0.01, 0.1),
    "ambient_temp_c": (0.01, 0.1),
    "lat_deg": (1e-7, 1.0),
    "lon_deg": (1e-7, 1.0),
    "gnss_alt_m": (0.1, 1.0),
    "pdop": (0.1, 1.0),
    "accel_pedal": (0.004, 0.0),
    "brake_pedal": (0.004, 0.0),
    "wheel_torque_nm": (0.2, 0.0),
    "motor_current_a": (0.2, 0.0),
    "speed_mps": (0.01 * WHEEL_RADIUS_M, 0.0),
}


def _truth(ride: dict[str, np.ndarray], name: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, ride["t_s"], ride[name])


def _max_slope(ride: dict[str, np.ndarray], name: str) -> float:
    return float(np.max(np.abs(np.diff(ride[name]) / np.diff(ride["t_s"]))))


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_round_trip_within_quantization(tmp_path: Path, ride: dict[str, np.ndarray], suffix: str) -> None:
    path = tmp_path / f"ride{suffix}"
    n = write_ride_log(path, ride, META)
    tel = read_log_telemetry(path)
    assert not tel.issues, tel.issues[:3]
    t = tel.columns["t_s"]
    # the 20 ms motor grid from 0 to the end of the ride
    assert t[0] == 0.0 and len(t) == 1001
    assert np.allclose(np.diff(t), 0.02, atol=1e-5)
    for name, (step, hold) in STEP_HOLD.items():
        got = tel.columns[name]
        ref = _truth(ride, name, t)
        # quantization (half a step, two halves for sums of L+R) + the hold of slower messages
        # + the in-cycle transmission offset (< 3 ms) + linear-interpolation error of the truth
        tol = step + _max_slope(ride, name) * (hold + 0.003) + 1e-9
        err = np.max(np.abs(got - ref))
        assert err <= tol, f"{name}: max error {err:.3g} > {tol:.3g}"
    dh = np.abs((tel.columns["heading_deg"] - _truth_heading(ride, t) + 180.0) % 360.0 - 180.0)
    assert np.max(dh) <= 0.01 + 2.0 * 1.003  # 2 deg/s held 1 s
    assert tel.meta["crew_mass_kg"] == "95.5" and tel.meta["ride_id"] == "4711"
    assert tel.meta["occupants"] == "2"
    assert tel.meta["start_utc"] == "2020-08-27T10:00:00.000Z"
    assert n == sum(1 for _ in LogFrames(path))


def _truth_heading(ride: dict[str, np.ndarray], t: np.ndarray) -> np.ndarray:
    unwrapped = np.degrees(np.unwrap(np.radians(ride["heading_deg"])))
    return np.mod(np.interp(t, ride["t_s"], unwrapped), 360.0)


def test_frame_rates_and_wheel_speed(ride: dict[str, np.ndarray]) -> None:
    codec = Codec()
    msgs = ride_to_messages(ride, META, codec)
    count = collections.Counter(codec.by_id[m.arbitration_id].name for m in msgs)
    # 20 s ride: 20 ms -> 1001 frames, 100 ms -> 201, 1000 ms -> 21
    assert count == {"BMS_PACK": 1001, "MOTOR_L": 1001, "MOTOR_R": 1001, "PEDALS": 1001,
                     "ENV_BME280": 201, "GNSS_POS": 21, "GNSS_STAT": 21, "RENTAL": 21}
    stamps = [m.timestamp for m in msgs]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # wheel speed = v / r on each side, torque and current split equally
    for m in msgs[:400]:
        dec = codec.decode_message(m)
        if dec.message == "MOTOR_L":
            t = m.timestamp - msgs[0].timestamp
            assert dec.signals["MotorSpeedL"] == pytest.approx(
                _truth(ride, "speed_mps", np.array([t]))[0] / WHEEL_RADIUS_M, abs=0.006)
            assert dec.signals["MotorTorqueL"] == pytest.approx(
                0.5 * _truth(ride, "wheel_torque_nm", np.array([t]))[0], abs=0.06)
        if dec.message == "RENTAL":
            assert dec.signals == {"RentalId": 4711, "Occupants": 2, "CrewMass": 95.5}
    # the motor messages go on CAN_Motor (can0), the datalogger's on CAN_Comfort (can1)
    assert {m.channel for m in msgs if m.arbitration_id in (0x110, 0x130)} == {"can0"}
    assert {m.channel for m in msgs if m.arbitration_id in (0x44, 0x400, 0x410)} == {"can1"}


def test_missing_columns_not_sent_or_not_available(tmp_path: Path) -> None:
    ride = make_ride(5.0, full=False)
    codec = Codec()
    msgs = ride_to_messages(ride, {}, codec)
    names = {codec.by_id[m.arbitration_id].name for m in msgs}
    assert names == {"BMS_PACK", "MOTOR_L", "MOTOR_R"}  # no GNSS, BME280, pedals, rental
    dec = codec.decode_message(next(m for m in msgs if m.arbitration_id == 0x110))
    assert math.isnan(dec.signals["MotorTorqueL"]) and math.isnan(dec.signals["MotorCurrentL"])
    path = tmp_path / "bare.log"
    write_ride_log(path, ride, {})
    tel = read_log_telemetry(path)
    assert set(tel.columns) == {"t_s", "speed_mps", "battery_voltage_v", "battery_current_a"}
    assert "crew_mass_kg" not in tel.meta


def test_gap_in_ride_column_is_sent_as_not_available(tmp_path: Path) -> None:
    ride = make_ride(20.0)
    ride["pressure_pa"][(ride["t_s"] > 5) & (ride["t_s"] < 12)] = np.nan
    path = tmp_path / "gap.log"
    write_ride_log(path, ride, {})
    tel = read_log_telemetry(path)
    t, p = tel.columns["t_s"], tel.columns["pressure_pa"]
    assert np.all(np.isnan(p[(t > 7) & (t < 10)]))  # > 1.5 s from any sample: not available
    assert np.all(np.isfinite(p[t < 4]))


def test_values_beyond_the_dbc_range_are_clipped_on_write() -> None:
    ride = make_ride(2.0, full=False)
    ride["battery_current_a"][:] = 900.0  # impossible for the pack, beyond the DBC max of 500 A
    codec = Codec()
    m = next(m for m in ride_to_messages(ride, {}, codec) if m.arbitration_id == 0x130)
    assert codec.decode_message(m).signals["PackCurrent"] == pytest.approx(500.0)


def test_decode_range_check_rejects_only_the_bad_signal() -> None:
    codec = Codec()
    # raw 0x7FFF in MotorSpeedL = 327.67 rad/s, beyond the 200 rad/s maximum; current fine
    data = bytearray(codec.encode("MOTOR_L", {"MotorSpeedL": 10.0, "MotorCurrentL": -12.3}))
    data[0:2] = (0x7FFF).to_bytes(2, "little")
    dec = codec.decode(0x110, bytes(data))
    assert dec.status == "out_of_range"
    assert math.isnan(dec.signals["MotorSpeedL"])
    assert dec.signals["MotorCurrentL"] == pytest.approx(-12.3)
    assert "MotorSpeedL" in dec.problems[0] and "outside [-200, 200]" in dec.problems[0]
    # cantools alone would have returned the impossible value
    raw = codec.db.get_message_by_frame_id(0x110).decode(bytes(data), decode_choices=False)
    assert raw["MotorSpeedL"] == pytest.approx(327.67)


def test_decode_dlc_unknown_error_frames() -> None:
    codec = Codec()
    assert codec.decode(0x110, b"\x00" * 7).status == "bad_dlc"
    assert "expected 8" in codec.decode(0x110, b"\x00" * 9).problems[0]
    assert codec.decode(0x44, b"\x00" * 8).status == "bad_dlc"  # rental is 5 bytes
    assert codec.decode(0x7FF, b"").status == "unknown_id"
    assert codec.decode(0x110, b"\x00" * 8, is_extended_id=True).status == "unknown_id"
    assert codec.decode(0x110, None, is_error_frame=True).status == "error_frame"
    assert codec.decode(0x110, None, is_remote_frame=True).status == "remote_frame"


def test_quantize_columns_equals_what_the_bus_delivers() -> None:
    ride = make_ride(3.0)
    for k, v in ride.items():
        if k != "t_s":
            ride[k] = np.full_like(v, v[7])  # constant signals: no interpolation or hold error
    q = quantize_columns(ride)
    codec = Codec()
    from biro_can_bridge.telemetry import telemetry_from_frames

    tel = telemetry_from_frames(enumerate(ride_to_messages(ride, {}, codec), 1), codec=codec)
    tel_cols = tel.columns
    for name in STEP_HOLD:
        assert tel_cols[name][5] == pytest.approx(q[name][5], abs=1e-9), name
        step = STEP_HOLD[name][0]
        assert abs(q[name][5] - ride[name][5]) <= step / 2 + 1e-9, name
        assert abs(q[name][5] / step - round(q[name][5] / step)) < 1e-6, name  # on the DBC grid


def test_unreadable_inputs_raise_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BiroInputError, match="not found"):
        read_log_telemetry(tmp_path / "nope.log")
    bad = tmp_path / "ride.trc"
    bad.write_text("x")
    with pytest.raises(BiroInputError, match="unsupported"):
        read_log_telemetry(bad)
    other = tmp_path / "other.log"
    other.write_text("(1.0) can0 7FF#0102\n(1.1) can0 7FF#0102\n")
    with pytest.raises(BiroInputError, match=r"other.log: no decodable BMS_PACK"):
        read_log_telemetry(other)
    # battery frames but no wheel speed at all: every row lacks a required value
    codec = Codec()
    bms = [m for m in ride_to_messages(make_ride(2.0, full=False), {}, codec) if m.arbitration_id == 0x130]
    only = tmp_path / "bms_only.log"
    only.write_text("".join(f"({m.timestamp:.6f}) can0 130#{m.data.hex()}\n" for m in bms))
    with pytest.raises(BiroInputError, match=r"bms_only.log: no usable rows .*speed_mps.*required value missing"):
        read_log_telemetry(only)
    with pytest.raises(BiroInputError, match="suffix"):
        write_ride_log(tmp_path / "x.txt", make_ride(1.0, full=False), {})


def test_truncated_and_corrupt_candump_log(tmp_path: Path, ride: dict[str, np.ndarray]) -> None:
    path = tmp_path / "ride.log"
    write_ride_log(path, ride, {})
    lines = path.read_text().splitlines()
    # corrupt three lines in the middle, truncate the last one in the middle of its payload
    bad_lines = [100, 2000, 3000]
    for k in bad_lines:
        lines[k - 1] = "(garbage) ### \x00\x13"
    lines[-1] = lines[-1][: lines[-1].index("#") + 5]
    path.write_text("\n".join(lines))
    tel = read_log_telemetry(path)
    reported = {i.line for i in tel.issues}
    assert set(bad_lines) <= reported and len(lines) in reported  # the truncated frame: bad DLC
    assert any("unparsable candump line" in i.reason for i in tel.issues if i.line == 100)
    assert any("DLC" in i.reason for i in tel.issues if i.line == len(lines))
    # every other frame still decoded: the good rows are all there
    frames = LogFrames(path)
    good = list(frames)
    assert len(good) == len(lines) - 3
    assert len(tel) >= 1000 - 3


def test_truncated_blf_keeps_the_frames_before(tmp_path: Path, ride: dict[str, np.ndarray]) -> None:
    path = tmp_path / "ride.blf"
    n = write_ride_log(path, ride, {})
    data = path.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) // 2])
    frames = LogFrames(cut)
    got = list(frames)
    assert 0 < len(got) < n
    # what was read is exactly the start of the full log
    full = [m for _, m in LogFrames(path)][: len(got)]
    assert all(a.equals(b, timestamp_delta=1e-6) for (_, a), b in zip(got, full, strict=True))
    tel = read_log_telemetry(cut)
    assert 0 < len(tel) < 1001


def test_clock_jump_backwards_in_a_log_keeps_every_row(tmp_path: Path, ride: dict[str, np.ndarray]) -> None:
    msgs = ride_to_messages(ride, {})
    for m in msgs[len(msgs) // 2 :]:
        m.timestamp -= 3600.0  # the logger's clock was set back an hour mid-ride
    path = tmp_path / "jump.log"
    # python-can's candump writer clamps backwards stamps itself: write the lines by hand
    path.write_text("".join(f"({m.timestamp:.6f}) {m.channel} {m.arbitration_id:03X}#{m.data.hex().upper()}\n"
                            for m in msgs))
    tel = read_log_telemetry(path)
    jumps = [i for i in tel.issues if "jumped back" in i.reason]
    assert len(jumps) == 1 and "3600" in jumps[0].reason
    t = tel.columns["t_s"]
    assert len(t) == 1001 and np.all(np.diff(t) > 0)
    assert np.max(np.diff(t)) < 0.021
