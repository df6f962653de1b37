"""Serialized ride messages (motor + battery at 50 Hz, CDR as the recorder receives them) for the
recorder fault tests, and a writer process to kill."""

from __future__ import annotations

import math
import textwrap

import numpy as np

from biro_bringup.bagio import typestore

T0 = 1_767_225_600.0  # 2026-01-01 00:00 UTC
MOTOR, BATTERY = "biro_interfaces/msg/MotorState", "sensor_msgs/msg/BatteryState"


def _stamp(ts, t: float):
    H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    sec = int(t)
    return H(stamp=T(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000), frame_id="base_link")


def ride_messages(i: int, speed_mps: float = 8.0, current_a: float = 20.0) -> list[tuple[str, str, bytes, int]]:
    """Sample i (t = T0 + 0.02 i): [(topic, type, cdr, t_ns)] for /biro/motor and /biro/battery;
    battery current positive discharging here (BatteryState carries it negative)."""
    ts = typestore()
    t = T0 + 0.02 * i
    m = ts.types[MOTOR](header=_stamp(ts, t), wheel_speed_left_radps=0.0, wheel_speed_right_radps=0.0,
                        vehicle_speed_mps=speed_mps, motor_current_left_a=0.0, motor_current_right_a=0.0,
                        motor_torque_left_nm=0.0, motor_torque_right_nm=0.0, inverter_temp_left_k=300.0,
                        inverter_temp_right_k=300.0, accel_pedal=0.3, brake_pedal=0.0)
    b = ts.types[BATTERY](header=_stamp(ts, t), voltage=48.0, temperature=20.0, current=-current_a, charge=math.nan,
                          capacity=math.nan, design_capacity=111.0, percentage=0.8, power_supply_status=2,
                          power_supply_health=1, power_supply_technology=3, present=True,
                          cell_voltage=np.array([], dtype=np.float32), cell_temperature=np.array([], dtype=np.float32),
                          location="", serial_number="")
    ns = int(round(t * 1e9))
    return [("/biro/motor", MOTOR, ts.serialize_cdr(m, MOTOR), ns),
            ("/biro/battery", BATTERY, ts.serialize_cdr(b, BATTERY), ns)]


def feed(rec, i: int) -> None:
    for topic, mtype, data, ns in ride_messages(i):
        rec.on_message(topic, mtype, data, ns, speed_mps=8.0 if topic == "/biro/motor" else None, header_ns=ns)


# A process recording samples as fast as it can (flush every 0.25 s); after each flush it prints
# how many whole samples are on disk for sure (a flush after sample i's motor message leaves its
# battery message in the next chunk: so i, not i + 1).
WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {here!r})
    from pathlib import Path
    from ridemsgs import feed
    from biro_bringup.bagio import RecorderConfig, RideRecorder
    rec = RideRecorder(RecorderConfig(Path({out!r}), flush_interval_s=0.25), log=lambda t: None)
    i, last = 0, rec._last_flush
    while True:
        feed(rec, i)
        if rec._last_flush != last:
            last = rec._last_flush
            print(i, flush=True)
        i += 1
""")
