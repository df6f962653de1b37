"""The TUM importer maps the logged motor torque (and the battery temperature) to extra telemetry columns."""

from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from biro_core.importers import import_ride
from biro_core.numerics import integrate
from biro_core.profile import load_profile
from biro_core.telemetry import read_telemetry, write_telemetry

ROOT = Path(__file__).resolve().parents[2]
HEAD = ("Time [s];Velocity [km/h];Motor Torque [Nm];Battery Voltage [V];Battery Current [A];"
        "Battery Temperature [\xb0C];Ambient Temperature [\xb0C]")


def test_torque_and_battery_temperature_become_extra_columns_and_survive_the_csv(tmp_path: Path) -> None:
    rows = ["0.0;0;0;390;-2;9.5;4", "0.1;36;55.5;389;-50;9.5;4", "0.2;36;-20;391;30;9.6;4", "0.3;36;x;389;-50;9.6;4"]
    src = tmp_path / "TripZ01.csv.gz"
    src.write_bytes(gzip.compress((HEAD + "\n" + "\n".join(rows) + "\n").encode("latin-1")))
    tel = import_ride(src, "tum-bmw-i3").telemetry
    assert {"motor_torque_nm", "battery_temp_c"} <= set(tel.extra_columns)
    torque = tel.columns["motor_torque_nm"]
    np.testing.assert_allclose(torque[:3], [0.0, 55.5, -20.0])  # as logged: N·m, motor side, regen negative
    assert np.isnan(torque[3]) and len(tel) == 4  # a bad torque cell costs the cell, not the row
    assert any(i.column == "Motor Torque [Nm]" and i.line == 5 for i in tel.issues)
    np.testing.assert_allclose(tel.columns["battery_temp_c"], [9.5, 9.5, 9.6, 9.6])
    np.testing.assert_allclose(tel.column("battery_current_a"), [2, 50, -30, 50])  # the flip is unchanged
    out = tmp_path / "z.csv"
    write_telemetry(out, tel)
    back = read_telemetry(out)
    np.testing.assert_allclose(back.columns["motor_torque_nm"][:3], [0.0, 55.5, -20.0])


@pytest.mark.realdata
def test_a01_torque_log_is_physical() -> None:
    """Independent truth: the battery delivers more than the motor shaft receives (T·ω_m, ω_m = i·v/r with the
    profile's gear ratio and wheel radius), and the shaft gets most of it on a summer trip without heating."""
    env = os.environ.get("BIRO_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    if not (base / "bmw_i3_tum").is_dir():
        pytest.skip(f"real data absent: set BIRO_REAL_DATA (looked in {base})")
    tel = import_ride(base / "bmw_i3_tum" / "TripA01.csv.gz", "tum-bmw-i3").telemetry
    prof = load_profile("bmw_i3")
    t, v = tel.column("t_s"), tel.column("speed_mps")
    omega = v * prof.effects["drive_map"]["gear_ratio"] / prof.vehicle["wheel_radius_m"]
    torque = np.nan_to_num(tel.columns["motor_torque_nm"])
    driving = torque > 0
    shaft = integrate(np.where(driving, torque * omega, 0.0), t)
    battery = integrate(np.where(driving, tel.column("battery_voltage_v") * tel.column("battery_current_a"), 0.0), t)
    assert 0.6 * battery < shaft < battery
    assert np.nanmax(torque) < 260.0  # the i3's motor: 250 N·m peak
