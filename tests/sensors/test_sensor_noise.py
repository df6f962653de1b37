"""Sensor noise model: each noise has the documented statistics and quantization step."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from biro_core.geo import EARTH_RADIUS_M
from biro_core.profile import load_profile
from biro_core.sensors import DEFAULT_NOISE, gauss_markov, gnss_fix_mask, weather_drift
from biro_core.sensors import apply_sensor_noise as _apply_sensor_noise

P = DEFAULT_NOISE
R_WHEEL = load_profile("biro").vehicle["wheel_radius_m"]  # the vehicle's number comes from its profile


def apply_sensor_noise(cols, rng, params=P):
    """The noise model for the Biro: its wheel radius from the 'biro' profile."""
    return _apply_sensor_noise(cols, rng, params, wheel_radius_m=R_WHEEL)


def _on_grid(x: np.ndarray, step: float) -> bool:
    x = x[np.isfinite(x)]
    return bool(np.all(np.abs(x / step - np.round(x / step)) < 1e-6))


def _const(n: int, **values: float) -> dict[str, np.ndarray]:
    cols = {"t_s": np.arange(n) * 0.1}
    cols.update({k: np.full(n, v) for k, v in values.items()})
    return cols


def test_voltage_current_noise_and_steps() -> None:
    n = 100_000
    cols = _const(n, battery_voltage_v=48.123, battery_current_a=-12.34)
    out = apply_sensor_noise(cols, np.random.default_rng(1))
    ev = out["battery_voltage_v"] - 48.123
    ei = out["battery_current_a"] + 12.34
    # quantization adds step²/12 to the variance
    assert np.std(ev) == pytest.approx(math.hypot(P.voltage_noise_v, P.voltage_step_v / math.sqrt(12)), rel=0.02)
    assert np.std(ei) == pytest.approx(math.hypot(P.current_noise_a, P.current_step_a / math.sqrt(12)), rel=0.02)
    assert abs(np.mean(ev)) < 0.002 and abs(np.mean(ei)) < 0.01  # no bias
    assert _on_grid(out["battery_voltage_v"], 0.01) and _on_grid(out["battery_current_a"], 0.1)
    assert cols["battery_voltage_v"][0] == 48.123  # inputs untouched (copies returned)


def test_speed_from_quantized_wheel_speeds_and_exact_standstill() -> None:
    n = 50_000
    v = np.where(np.arange(n) < n // 2, 0.0, 8.0)
    out = apply_sensor_noise({"t_s": np.arange(n) * 0.1, "speed_mps": v}, np.random.default_rng(2))
    s = out["speed_mps"]
    assert np.all(s[: n // 2] == 0.0)  # encoders read zero at standstill
    err = s[n // 2 :] - 8.0
    per_wheel = math.hypot(P.wheel_speed_noise_rad_s, P.wheel_speed_step_rad_s / math.sqrt(12))
    assert np.std(err) == pytest.approx(R_WHEEL * per_wheel / math.sqrt(2), rel=0.03)
    # the mean of two wheels moves in half steps of 0.01 rad/s
    assert _on_grid(s, R_WHEEL * P.wheel_speed_step_rad_s / 2)
    assert np.all(s >= 0)
    creep = apply_sensor_noise({"t_s": np.arange(100.0), "speed_mps": np.full(100, 0.03)}, np.random.default_rng(2))
    assert np.all(creep["speed_mps"] == 0.0)  # below 0.05 m/s the encoders give no pulses


def test_wheel_radius_is_the_profiles() -> None:
    """The encoders quantize rad/s: the speed step is r·0.005 rad/s for the radius the caller's profile gives."""
    r_i3 = load_profile("bmw_i3").vehicle["wheel_radius_m"]
    v = np.full(5000, 8.0)
    cols = {"t_s": np.arange(5000) * 0.1, "speed_mps": v}
    s = _apply_sensor_noise(cols, np.random.default_rng(2), wheel_radius_m=r_i3)["speed_mps"]
    assert _on_grid(s, r_i3 * P.wheel_speed_step_rad_s / 2)
    assert not _on_grid(s, R_WHEEL * P.wheel_speed_step_rad_s / 2)


def test_soc_whole_percent_and_pedal_steps() -> None:
    soc = np.linspace(80.0, 76.3, 1000)
    ped = np.linspace(0, 1, 1000)
    out = apply_sensor_noise(
        {"t_s": np.arange(1000.0), "soc_pct": soc, "accel_pedal": ped}, np.random.default_rng(3)
    )
    assert set(np.unique(out["soc_pct"])) == {76.0, 77.0, 78.0, 79.0, 80.0}
    assert np.abs(out["soc_pct"] - soc).max() <= 0.5
    assert _on_grid(out["accel_pedal"], 0.004) and np.abs(out["accel_pedal"] - ped).max() <= 0.002 + 1e-12


def test_barometer_noise_resolution_temperature_coefficient() -> None:
    n = 20_000
    base = _const(n, pressure_pa=98_000.0, ambient_temp_c=P.pressure_temp_ref_c)
    out = apply_sensor_noise(base, np.random.default_rng(4))
    x = out["pressure_pa"]
    assert _on_grid(x, P.pressure_step_pa)
    # white noise from successive differences (the slow drift hardly moves in 0.1 s)
    white = np.std(np.diff(x)) / math.sqrt(2)
    assert white == pytest.approx(math.hypot(P.pressure_noise_pa, P.pressure_step_pa / math.sqrt(12)), rel=0.05)
    # temperature coefficient: a 0..40 °C ramp, one coefficient per ride within ±1.5 Pa/K
    no_drift = dataclasses.replace(P, pressure_drift_rate_pa_per_h=0.0)
    slopes = []
    for seed in range(40):
        temp = np.linspace(0, 40, 2000)
        cols = {"t_s": np.arange(2000) * 0.1, "pressure_pa": np.full(2000, 98_000.0), "ambient_temp_c": temp}
        y = apply_sensor_noise(cols, np.random.default_rng(seed), no_drift)["pressure_pa"]
        slopes.append(np.polyfit(temp, y, 1)[0])
    slopes = np.array(slopes)
    assert np.all(np.abs(slopes) <= P.pressure_temp_coeff_pa_per_k + 0.01)
    assert slopes.max() > 0.7 and slopes.min() < -0.7  # spread over the band, both signs
    # uniform on ±1.5: std 1.5/sqrt(3)
    assert np.std(slopes) == pytest.approx(1.5 / math.sqrt(3), rel=0.3)


def test_weather_drift_magnitude_after_one_hour() -> None:
    t = np.arange(0, 3601.0, 2.0)
    ends = np.array([weather_drift(t, 50.0, 3600.0, np.random.default_rng(s))[-1] for s in range(300)])
    tau, T, sigma = 3600.0, 3600.0, 50.0 / 3600.0
    expected = sigma * math.sqrt(2 * tau**2 * (T / tau - 1 + math.exp(-T / tau)))
    assert np.std(ends) == pytest.approx(expected, rel=0.15)  # ~43 Pa: "±0.5 hPa/h"
    # smooth at the second scale: 1 s changes are tiny compared with the sensor noise
    d = weather_drift(np.arange(0, 3600.0, 1.0), 50.0, 3600.0, np.random.default_rng(9))
    assert np.abs(np.diff(d)).max() < 0.1


def test_temperature_offset_and_steps() -> None:
    offs = []
    for seed in range(60):
        out = apply_sensor_noise(_const(500, ambient_temp_c=5.0), np.random.default_rng(seed))
        assert _on_grid(out["ambient_temp_c"], 0.01)
        offs.append(np.mean(out["ambient_temp_c"]) - 5.0)
    offs = np.array(offs)
    assert np.all(np.abs(offs) <= P.temp_offset_c + 0.005)
    assert np.std(offs) == pytest.approx(P.temp_offset_c / math.sqrt(3), rel=0.3)


def test_gnss_fixes_noise_scaled_by_pdop_and_vertical_worse() -> None:
    n = 300_000  # 30,000 s at 10 Hz: 30,000 fixes, ~1500 correlation times
    lat0, lon0 = 49.8388478, 18.1391908
    cols = _const(n, lat_deg=lat0, lon_deg=lon0, gnss_alt_m=250.0, pdop=1.8, speed_mps=5.0, heading_deg=90.0)
    out = apply_sensor_noise(cols, np.random.default_rng(5))
    fix = gnss_fix_mask(cols["t_s"], 1.0)
    assert fix.sum() == 30_000
    for name in ("lat_deg", "lon_deg", "gnss_alt_m", "pdop", "heading_deg"):
        assert np.all(np.isnan(out[name][~fix])) and np.all(np.isfinite(out[name][fix])), name
    pdop = out["pdop"][fix]
    assert pdop.min() >= 1.5 and pdop.max() <= 4.0 and _on_grid(pdop, 0.1)
    assert pdop.min() < 1.8 and pdop.max() > 3.5  # the range is used
    sigma = P.gnss_h_noise_per_pdop_m * pdop
    north = np.radians(out["lat_deg"][fix] - lat0) * EARTH_RADIUS_M
    east = np.radians(out["lon_deg"][fix] - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    up = out["gnss_alt_m"][fix] - 250.0
    assert np.std(north / sigma) == pytest.approx(1.0, rel=0.06)
    assert np.std(east / sigma) == pytest.approx(1.0, rel=0.06)
    assert np.std(up / (3 * sigma)) == pytest.approx(1.0, rel=0.06)
    # ~2.5 m per axis at pDOP 2
    assert np.sqrt(np.mean(north[np.abs(pdop - 2) < 0.06] ** 2)) == pytest.approx(2.5, rel=0.15)
    # errors are correlated over ~10 s, not white
    r1 = np.corrcoef((north / sigma)[:-1], (north / sigma)[1:])[0, 1]
    assert r1 == pytest.approx(math.exp(-1.0 / P.gnss_corr_time_s), abs=0.03)
    # course noise at 5 m/s: atan(0.1/5) = 1.15°
    h = out["heading_deg"][fix]
    err = (h - 90.0 + 180.0) % 360.0 - 180.0
    assert np.std(err) == pytest.approx(math.degrees(math.atan(0.1 / 5.0)), rel=0.05)


def test_gnss_course_missing_when_slow_and_fix_mask_irregular() -> None:
    t = np.array([0.0, 0.4, 0.9, 1.05, 1.5, 2.7, 3.0, 3.01])
    np.testing.assert_array_equal(gnss_fix_mask(t, 1.0), [1, 0, 0, 1, 0, 1, 1, 0])
    cols = {"t_s": np.arange(50.0), "speed_mps": np.full(50, 0.2), "heading_deg": np.full(50, 10.0)}
    assert np.all(np.isnan(apply_sensor_noise(cols, np.random.default_rng(0))["heading_deg"]))


def test_gauss_markov_is_stationary_with_given_sigma() -> None:
    x = gauss_markov(200_000, 1.0, 5.0, 2.0, np.random.default_rng(6))
    assert np.std(x) == pytest.approx(2.0, rel=0.03)
    assert np.corrcoef(x[:-5], x[5:])[0, 1] == pytest.approx(math.exp(-1.0), abs=0.02)


def test_unknown_columns_and_nan_pass_through() -> None:
    cols = _const(10, wheel_rpm=123.0, elevation_m=250.0)
    cols["battery_voltage_v"] = np.full(10, np.nan)
    out = apply_sensor_noise(cols, np.random.default_rng(0))
    np.testing.assert_array_equal(out["wheel_rpm"], 123.0)
    np.testing.assert_array_equal(out["elevation_m"], 250.0)
    assert np.all(np.isnan(out["battery_voltage_v"]))


def test_same_seed_same_noise() -> None:
    cols = _const(1000, battery_voltage_v=48.0, pressure_pa=98_000.0, lat_deg=49.8, lon_deg=18.1)
    a = apply_sensor_noise(cols, np.random.default_rng(11))
    b = apply_sensor_noise(cols, np.random.default_rng(11))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
