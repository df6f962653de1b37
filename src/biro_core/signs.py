"""Sign conventions that differ between the project and its outside interfaces, converted once.

Inside the project and in the telemetry CSV the battery current is **positive when the battery
discharges**. ROS `sensor_msgs/BatteryState.current` is negative while discharging (its message
definition). The CAN bus of the Biro reports the pack current as the DBC says (see biro.dbc).
"""

from __future__ import annotations

from typing import Any


def battery_state_current(current_discharge_positive_a: Any) -> Any:
    """Project current (A, + discharging) -> `sensor_msgs/BatteryState.current` (A, − discharging)."""
    return -current_discharge_positive_a


def from_battery_state_current(battery_state_current_a: Any) -> Any:
    """`sensor_msgs/BatteryState.current` (A, − discharging) -> project current (A, + discharging)."""
    return -battery_state_current_a
