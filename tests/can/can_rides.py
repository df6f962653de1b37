"""Synthetic rides with known signals for the CAN tests."""

from __future__ import annotations

import numpy as np


def make_ride(duration_s: float = 20.0, dt: float = 0.1, *, full: bool = True) -> dict[str, np.ndarray]:
    """A smooth ride: every contract column (or only the required ones), known analytically."""
    t = np.arange(0.0, duration_s + 1e-9, dt)
    ride = {
        "t_s": t,
        "speed_mps": 6.0 + 4.0 * np.sin(t / 5.0),
        "battery_voltage_v": 48.0 - 0.02 * t,
        "battery_current_a": 30.0 * np.sin(t / 3.0),  # positive discharging, negative recuperating
    }
    if full:
        ride.update(
            soc_pct=80.0 - 0.01 * t,
            pressure_pa=98631.2 - 2.0 * t,
            ambient_temp_c=5.1 + 0.01 * t,
            lat_deg=49.8388478 + 2e-5 * t,
            lon_deg=18.1391908 + 1e-5 * t,
            gnss_alt_m=278.4 + 0.05 * t,
            pdop=1.9 + 0.0 * t,
            heading_deg=np.mod(350.0 + 2.0 * t, 360.0),
            accel_pedal=0.5 + 0.4 * np.sin(t),
            brake_pedal=np.clip(-np.sin(t), 0.0, 1.0),
            wheel_torque_nm=150.0 * np.sin(t / 2.0),
            motor_current_a=28.0 * np.sin(t / 3.0),
        )
    return ride
