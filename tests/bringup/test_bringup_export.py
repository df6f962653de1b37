"""biro export: a bag of known signals -> telemetry CSV v1 -> read back, values and signs checked."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from biro_bringup.bagio import RecorderConfig, RideRecorder, typestore
from biro_core.telemetry import read_telemetry

T0 = 1_760_000_000.0


def _stamp(ts, t: float):
    H = ts.types["std_msgs/msg/Header"]
    T = ts.types["builtin_interfaces/msg/Time"]
    return H(stamp=T(sec=int(t), nanosec=round((t - int(t)) * 1e9)), frame_id="")


def _msg(ts, msgtype: str, **fields):
    cls = ts.types[msgtype]
    defaults = {}
    for name, ftype in cls.__dataclass_fields__.items():
        if name in fields:
            continue
        defaults[name] = 0.0 if ftype.type in ("float", "float64", "float32") else 0
    return cls(**{**defaults, **fields})


def _speed(t: float) -> float:
    return 5.0 + 4.0 * np.sin(t / 3.0)


def make_bag(out: Path, seconds: float = 20.0, rental_id: int = 4711, speed_scale: float = 1.0) -> Path:
    """A ride: motor + battery at 50 Hz (battery 5 ms later), pressure/temp 10 Hz, fix/gnss/rental 1 Hz;
    speed = speed_scale x _speed(t)."""
    ts = typestore()
    rec = RideRecorder(RecorderConfig(out, flush_interval_s=60), log=lambda t: None)
    msgs = []
    n = int(seconds * 50)
    for i in range(n):
        t = T0 + i * 0.02
        msgs.append((t, "/biro/motor", "biro_interfaces/msg/MotorState", ts.types["biro_interfaces/msg/MotorState"](
            header=_stamp(ts, t), wheel_speed_left_radps=0.0, wheel_speed_right_radps=0.0,
            vehicle_speed_mps=float(speed_scale * _speed(t - T0)), motor_current_left_a=0.0, motor_current_right_a=0.0,
            motor_torque_left_nm=0.0, motor_torque_right_nm=0.0, inverter_temp_left_k=300.0,
            inverter_temp_right_k=300.0, accel_pedal=0.3, brake_pedal=0.0)))
        BS = ts.types["sensor_msgs/msg/BatteryState"]
        tb = t + 0.005
        msgs.append((tb, "/biro/battery", "sensor_msgs/msg/BatteryState", BS(
            header=_stamp(ts, tb), voltage=48.0 - 0.01 * i, temperature=20.0, current=-(10.0 + 0.1 * i),
            charge=math.nan, capacity=math.nan, design_capacity=111.0, percentage=0.8 - 1e-4 * i, power_supply_status=2,
            power_supply_health=1, power_supply_technology=3, present=True, cell_voltage=np.array([], dtype=np.float32),
            cell_temperature=np.array([], dtype=np.float32), location="", serial_number="")))
        if i % 5 == 0:
            FP = ts.types["sensor_msgs/msg/FluidPressure"]
            TP = ts.types["sensor_msgs/msg/Temperature"]
            msgs.append((t, "/biro/pressure", "sensor_msgs/msg/FluidPressure",
                         FP(header=_stamp(ts, t), fluid_pressure=98000.0 + i, variance=0.0)))
            msgs.append((t, "/biro/ambient_temperature", "sensor_msgs/msg/Temperature",
                         TP(header=_stamp(ts, t), temperature=5.5, variance=0.0)))
        if i % 50 == 10:
            k = i // 50
            NS = ts.types["sensor_msgs/msg/NavSatStatus"]
            FX = ts.types["sensor_msgs/msg/NavSatFix"]
            msgs.append((t, "/biro/fix", "sensor_msgs/msg/NavSatFix", FX(
                header=_stamp(ts, t), status=NS(status=0, service=1), latitude=49.8 + 1e-4 * k, longitude=18.1,
                altitude=278.0 + k, position_covariance=np.zeros(9), position_covariance_type=0)))
            GS = ts.types["biro_interfaces/msg/GnssStatus"]
            msgs.append((t, "/biro/gnss", "biro_interfaces/msg/GnssStatus", GS(
                header=_stamp(ts, t), pdop=1.5, course_rad=-math.pi / 2, ground_speed_mps=5.0, satellites=9)))
            RI = ts.types["biro_interfaces/msg/RentalInfo"]
            msgs.append((t, "/biro/rental", "biro_interfaces/msg/RentalInfo", RI(
                header=_stamp(ts, t), rental_id=rental_id, occupants=2, crew_mass_kg=155.0)))
    for t, topic, mtype, m in sorted(msgs, key=lambda x: x[0]):
        rec.on_message(topic, mtype, ts.serialize_cdr(m, mtype), int(t * 1e9) + 3_000_000,
                       speed_mps=m.vehicle_speed_mps if topic == "/biro/motor" else None)
    rec.close()
    return rec.bags[0]


def test_export_round_trip(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "rides")
    csv = tmp_path / "ride.csv"
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", "export", str(bag), "--csv", str(csv)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert csv.read_text().startswith("# biro-telemetry: 1\n")
    tel = read_telemetry(csv)
    assert not tel.issues
    assert tel.meta["crew_mass_kg"] == "155" and tel.meta["ride_id"] == "4711"
    assert tel.meta["start_utc"].startswith("2025-10-09T08:53:20")
    t = tel.columns["t_s"]
    # Motor sample 0 precedes the first battery sample (5 ms later): rows start at motor sample 1,
    # and row j (motor sample j+1) holds battery sample j.
    assert len(t) == 999 and t[0] == 0.0 and np.allclose(np.diff(t), 0.02, atol=1e-3)
    j = np.arange(999)
    k = j + 1
    assert np.allclose(tel.columns["speed_mps"], _speed(k * 0.02), atol=1e-3)
    assert np.allclose(tel.columns["battery_current_a"], 10.0 + 0.1 * j, atol=0.006)  # sign flipped
    assert np.allclose(tel.columns["battery_voltage_v"], 48.0 - 0.01 * j, atol=0.006)
    assert np.allclose(tel.columns["soc_pct"], 100 * (0.8 - 1e-4 * j), atol=0.006)
    # 10 Hz pressure held between updates; 1 Hz GNSS empty before the first fix (motor sample 10).
    assert np.allclose(tel.columns["pressure_pa"], 98000.0 + 5 * (k // 5), atol=0.06)
    assert np.all(np.isnan(tel.columns["lat_deg"][:9])) and tel.columns["lat_deg"][9] == pytest.approx(49.8)
    assert tel.columns["gnss_alt_m"][-1] == pytest.approx(278.0 + 19)
    assert np.allclose(tel.columns["heading_deg"][9:], 270.0)
    assert np.allclose(tel.columns["ambient_temp_c"], 5.5) and np.allclose(tel.columns["accel_pedal"], 0.3)


def test_export_starts_where_both_streams_exist(tmp_path: Path) -> None:
    from biro_bringup.export import bag_to_telemetry

    tel = bag_to_telemetry(make_bag(tmp_path / "rides", seconds=2.0))
    # The first motor row precedes the first battery message by 5 ms: it is not exported.
    assert len(tel) == 99
    assert tel.columns["battery_current_a"][0] == pytest.approx(10.0, abs=0.01)


def test_export_bad_input_exit_2(tmp_path: Path) -> None:
    rec = RideRecorder(RecorderConfig(tmp_path / "other"), log=lambda t: None)  # a bag without the ride topics
    ts = typestore()
    TP = ts.types["sensor_msgs/msg/Temperature"]
    msg = TP(header=_stamp(ts, T0), temperature=5.0, variance=0.0)
    rec.on_message("/biro/ambient_temperature", "sensor_msgs/msg/Temperature",
                   ts.serialize_cdr(msg, "sensor_msgs/msg/Temperature"), int(T0 * 1e9))
    rec.close()
    cases = [tmp_path / "nope", tmp_path, rec.bags[0]]
    for bag in cases:
        cmd = [sys.executable, "-m", "biro_core.cli", "export", str(bag), "--csv", str(tmp_path / "o.csv")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert str(bag) in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_load_ride_opens_a_bag_by_its_directory_and_by_its_mcap(tmp_path: Path) -> None:
    """Every command opens a RIDE through biro_core.ride.load_ride; the bag reader is biro_bringup's plugin."""
    from biro_core.ride import load_ride

    bag = make_bag(tmp_path / "rides", seconds=4.0)
    mcaps = sorted(bag.glob("*.mcap"))
    assert len(mcaps) == 1
    by_dir, by_mcap = load_ride(bag), load_ride(mcaps[0])
    for tel in (by_dir, by_mcap):
        assert len(tel) == 199  # 200 motor rows less the one before the first battery message
        j = np.arange(199)
        assert np.allclose(tel.columns["speed_mps"], _speed((j + 1) * 0.02), atol=1e-3)
        assert np.allclose(tel.columns["battery_current_a"], 10.0 + 0.1 * j, atol=0.006)  # + discharging
        assert tel.meta["crew_mass_kg"] == "155"
    assert by_dir.columns.keys() == by_mcap.columns.keys()


def test_load_ride_refuses_what_is_no_bag_in_one_line(tmp_path: Path) -> None:
    from biro_core.errors import BiroInputError
    from biro_core.ride import load_ride

    bag = make_bag(tmp_path / "rides", seconds=2.0)
    mcap = next(bag.glob("*.mcap"))
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes())
    (cut / mcap.name).write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2 + 7])  # cut inside a record
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "ride.mcap").write_bytes(mcap.read_bytes())  # an .mcap without its metadata.yaml
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = {
        tmp_path / "rides": "give one of the bags in it: " + bag.name,  # the folder the recorder writes into
        empty: "not a rosbag2 bag (no metadata.yaml)",
        lone / "ride.mcap": "not a rosbag2 bag (no metadata.yaml beside it)",
        cut: "cannot read the bag",
        tmp_path / "missing.mcap": "no such file or directory",
    }
    for path, why in cases.items():
        with pytest.raises(BiroInputError) as err:
            load_ride(path)
        msg = str(err.value)
        assert why in msg and str(path.name) in msg, msg
        assert "\n" not in msg and msg.isprintable(), msg
