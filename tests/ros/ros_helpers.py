"""Messages for feeding nodes in-process (the tests of tests/ros)."""

from __future__ import annotations

from typing import Any


def stamp(msg: Any, t: float) -> Any:
    """Set msg.header.stamp to t seconds (bus time)."""
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
    return msg


def battery(t: float, current_a: float = 10.0, voltage_v: float = 50.0) -> Any:
    """BatteryState at t drawing `current_a` (ROS sign: negative when discharging)."""
    from sensor_msgs.msg import BatteryState

    b = stamp(BatteryState(), t)
    b.voltage, b.current, b.percentage = voltage_v, -current_a, 0.8
    return b


def motor(t: float, speed: float = 8.0) -> Any:
    from biro_interfaces.msg import MotorState

    m = stamp(MotorState(), t)
    m.vehicle_speed_mps = speed
    return m


def drive(node: Any, t0: float, samples: int, speed: float = 8.0, current_a: float = 10.0,
          each: Any = None) -> float:
    """Feed the dynamics node `samples` battery + motor pairs at 50 Hz from t0; returns the next t."""
    t = t0
    for _ in range(samples):
        node.on_input("battery", battery(t, current_a))
        node.on_motor(motor(t, speed))
        if each is not None:
            each()
        t += 0.02
    return t
