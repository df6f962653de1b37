"""Inputs for the command-line tests: one short simulated ride written as every RIDE kind, and bad files.

The ride is `biro simulate --cycle ece15` (195 s, about 1 km), made once per session; the bag is written
with the project's own recorder (biro_bringup.bagio.RideRecorder, rosbags, no ROS running) from the
ride's columns, and the candump log by `biro simulate --can`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from biro_core.cli import main
from biro_core.telemetry import read_telemetry

T0_S = 1_767_225_600.0  # 2026-01-01T00:00:00Z, the simulator's start_utc


def _header(ts, t: float):
    H = ts.types["std_msgs/msg/Header"]
    T = ts.types["builtin_interfaces/msg/Time"]
    return H(stamp=T(sec=int(t), nanosec=round((t - int(t)) * 1e9) % 1_000_000_000), frame_id="")


def write_ride_bag(csv: Path, out_dir: Path) -> Path:
    """The telemetry CSV `csv` as a project bag (motor, battery, pressure, temperature): its folder."""
    from biro_bringup.bagio import RecorderConfig, RideRecorder, typestore

    ts = typestore()
    cols = read_telemetry(csv).columns
    rec = RideRecorder(RecorderConfig(out_dir, park_time_s=1e9, flush_interval_s=60), log=lambda _t: None)
    MS = ts.types["biro_interfaces/msg/MotorState"]
    BS = ts.types["sensor_msgs/msg/BatteryState"]
    FP = ts.types["sensor_msgs/msg/FluidPressure"]
    TP = ts.types["sensor_msgs/msg/Temperature"]
    empty = np.array([], dtype=np.float32)

    def col(name: str, i: int, default: float = math.nan) -> float:
        return float(cols[name][i]) if name in cols else default

    for i, t_rel in enumerate(cols["t_s"]):
        t = T0_S + float(t_rel)
        v = col("speed_mps", i)
        msgs = [
            ("/biro/motor", "biro_interfaces/msg/MotorState", MS(
                header=_header(ts, t), wheel_speed_left_radps=0.0, wheel_speed_right_radps=0.0, vehicle_speed_mps=v,
                motor_current_left_a=0.0, motor_current_right_a=0.0, motor_torque_left_nm=0.0,
                motor_torque_right_nm=0.0, inverter_temp_left_k=300.0, inverter_temp_right_k=300.0,
                accel_pedal=col("accel_pedal", i, 0.0), brake_pedal=col("brake_pedal", i, 0.0))),
            ("/biro/battery", "sensor_msgs/msg/BatteryState", BS(
                header=_header(ts, t), voltage=col("battery_voltage_v", i), temperature=20.0,
                current=-col("battery_current_a", i),  # ROS: negative while discharging
                charge=math.nan, capacity=math.nan, design_capacity=111.0, percentage=col("soc_pct", i) / 100.0,
                power_supply_status=2, power_supply_health=1, power_supply_technology=3, present=True,
                cell_voltage=empty, cell_temperature=empty, location="", serial_number="")),
        ]
        if "pressure_pa" in cols:
            msgs.append(("/biro/pressure", "sensor_msgs/msg/FluidPressure",
                         FP(header=_header(ts, t), fluid_pressure=col("pressure_pa", i), variance=0.0)))
        if "ambient_temp_c" in cols:
            msgs.append(("/biro/ambient_temperature", "sensor_msgs/msg/Temperature",
                         TP(header=_header(ts, t), temperature=col("ambient_temp_c", i), variance=0.0)))
        for topic, mtype, m in msgs:
            rec.on_message(topic, mtype, ts.serialize_cdr(m, mtype), int(t * 1e9),
                           speed_mps=v if topic == "/biro/motor" else None, header_ns=int(t * 1e9))
    rec.close()
    assert len(rec.bags) == 1, rec.bags
    return rec.bags[0]


@pytest.fixture(scope="session")
def cli_inputs(tmp_path_factory) -> dict[str, Path]:
    """name -> path: csv, bag (folder), mcap (its file), candump, empty, binary, latin1, nobag (folder), missing."""
    root = tmp_path_factory.mktemp("cli-inputs")
    csv, log = root / "ride.csv", root / "ride.log"
    assert main(["simulate", "--cycle", "ece15", "--csv", str(csv), "--can", str(log)]) == 0
    bag = write_ride_bag(csv, root / "rides")
    (mcap,) = sorted(bag.glob("*.mcap"))
    (root / "empty.csv").write_bytes(b"")
    # a binary file: NUL, escape sequences (clear screen, retitle the terminal), undecodable bytes
    (root / "binary.bin").write_bytes(b"\x00\x01\x1b[2J\x1b]0;pwned\x07\xff\xfe" + bytes(range(256)) * 4)
    # text that is not UTF-8 (latin-1 umlauts), with a control byte in it
    (root / "latin1.txt").write_bytes("Größe;Wärme;Ölstand\n1;2;3\n\x1b[31mrot\n".encode("latin-1"))
    nobag = root / "nobag"
    nobag.mkdir()
    (nobag / "notes.txt").write_text("not a bag\n")
    return {
        "csv": csv, "bag": bag, "mcap": mcap, "candump": log, "empty": root / "empty.csv",
        "binary": root / "binary.bin", "latin1": root / "latin1.txt", "nobag": nobag, "missing": root / "missing.csv",
    }
