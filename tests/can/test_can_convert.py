"""Sample -> message fields: signs and units at the ROS edge, motor L/R pairing."""

from __future__ import annotations

import math

import pytest

from biro_can_bridge import convert
from biro_can_bridge.codec import WHEEL_RADIUS_M
from biro_can_bridge.receiver import Sample


def _s(message: str, t: float, **signals: float) -> Sample:
    return Sample(message, t, t, dict(signals))


def test_battery_sign_soc_and_status() -> None:
    f = convert.battery_fields(_s("BMS_PACK", 1.0, PackVoltage=47.2, PackCurrent=35.0, PackSoc=81.5,
                                  BatteryTempMax=31.0, BatteryTempMin=24.0))
    assert f["current"] == -35.0  # bus: +35 A discharging -> ROS: -35 A
    assert f["power_supply_status"] == convert.POWER_SUPPLY_STATUS_DISCHARGING
    assert f["percentage"] == pytest.approx(0.815) and f["temperature"] == 31.0
    regen = convert.battery_fields(_s("BMS_PACK", 1.0, PackVoltage=49.0, PackCurrent=-20.0, PackSoc=math.nan))
    assert regen["current"] == 20.0 and regen["power_supply_status"] == convert.POWER_SUPPLY_STATUS_CHARGING
    assert math.isnan(regen["percentage"])


def test_units_of_environment_gnss_rental() -> None:
    env = convert.environment_fields(_s("ENV_BME280", 0.0, AmbientPressure=98631.25, AmbientTemp=5.1,
                                        AmbientHumidity=63.0))
    assert env == {"pressure_pa": 98631.25, "temperature_c": 5.1, "relative_humidity": pytest.approx(0.63)}
    g = convert.gnss_status_fields(_s("GNSS_STAT", 0.0, GnssPdop=1.9, GnssCourse=90.0, GnssGroundSpeed=3.0,
                                      GnssSatellites=math.nan))
    assert g["course_rad"] == pytest.approx(math.pi / 2) and g["satellites"] == 0
    r = convert.rental_fields(_s("RENTAL", 0.0, RentalId=4711, Occupants=2, CrewMass=152.5))
    assert r == {"rental_id": 4711, "occupants": 2, "crew_mass_kg": 152.5}
    stat = _s("GNSS_STAT", 0.9, GnssAltitude=278.4, GnssPdop=2.0)
    fix = convert.navsatfix_fields(_s("GNSS_POS", 1.0, GnssLatitude=49.8, GnssLongitude=18.1), stat, 3.0)
    assert fix["altitude"] == 278.4 and fix["position_covariance"][0] == pytest.approx(36.0)
    nofix = convert.navsatfix_fields(_s("GNSS_POS", 5.0, GnssLatitude=math.nan, GnssLongitude=math.nan), stat)
    assert nofix["status"] == convert.STATUS_NO_FIX and math.isnan(nofix["altitude"])  # stat too old


def test_motor_pairs_and_survives_a_dead_side() -> None:
    a = convert.MotorAssembler()
    out = []
    for k in range(10):
        t = 0.02 * k
        out += a.add(_s("PEDALS", t, AccelPedal=0.4, BrakePedal=0.0))
        out += a.add(_s("MOTOR_L", t + 0.0006, MotorSpeedL=20.0, MotorCurrentL=10.0, MotorTorqueL=30.0,
                        InverterTempL=40.0))
        if k < 5:  # the right inverter dies after five cycles
            out += a.add(_s("MOTOR_R", t + 0.0012, MotorSpeedR=22.0, MotorCurrentR=11.0, MotorTorqueR=31.0,
                            InverterTempR=41.0))
    # 5 pairs + 5 left-only: the first lone one a cycle late, then at once (right side timed out)
    assert len(out) == 10
    t0, f0 = out[0]
    assert t0 == pytest.approx(0.0012)
    assert f0["vehicle_speed_mps"] == pytest.approx(21.0 * WHEEL_RADIUS_M)
    assert f0["inverter_temp_left_k"] == pytest.approx(313.15) and f0["accel_pedal"] == 0.4
    t5, f5 = out[5]
    assert math.isnan(f5["wheel_speed_right_radps"]) and f5["vehicle_speed_mps"] == pytest.approx(
        20.0 * WHEEL_RADIUS_M)
    stamps = [t for t, _ in out]
    assert stamps == sorted(stamps)


def test_the_wheel_radius_is_the_profiles() -> None:
    """The bus's wheel speeds become m/s with the biro profile's radius (paper Table 2: 0.2526 m), no copy of it."""
    from biro_core.profile import load_profile

    assert WHEEL_RADIUS_M == load_profile("biro").vehicle["wheel_radius_m"] == 0.2526
