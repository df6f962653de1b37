"""Sensor noise and quantization for simulated rides (`biro simulate --noise default`).

The simulator produces true signals; a real logger never sees those. `apply_sensor_noise`
turns true telemetry columns (contract §1 names and units) into what the Biro's sensors and
CAN signals would report, so that diagnosis, fusion and fitting are tested against realistic
input. Each parameter is in `SensorNoise` and tabled in docs/telemetry.md.

Signs are unchanged: `battery_current_a` positive when the battery discharges; speed >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biro_core.geo import from_local_m


@dataclass(frozen=True)
class SensorNoise:
    """Noise and quantization of each sensor (1σ values unless said otherwise)."""

    # CAN wheel speed (DBC MotorSpeedL/R: 0.01 rad/s steps), speed = r · mean(left, right)
    wheel_speed_step_rad_s: float = 0.01
    wheel_speed_noise_rad_s: float = 0.04  # ~1 cm/s per wheel; encoders read 0 at standstill
    standstill_mps: float = 0.05
    # pack voltage and current (DBC PackVoltage 0.01 V, PackCurrent 0.1 A)
    voltage_step_v: float = 0.01
    voltage_noise_v: float = 0.05
    current_step_a: float = 0.1
    current_noise_a: float = 0.3
    # SOC as the car reports it: whole percent (the BMS/dashboard value)
    soc_step_pct: float = 1.0
    # BME280 barometer (datasheet; paper §3.1.1)
    pressure_noise_pa: float = 0.2  # RMS noise
    pressure_step_pa: float = 0.18  # resolution
    pressure_temp_coeff_pa_per_k: float = 1.5  # ± bound; one value per ride, drawn uniformly
    pressure_temp_ref_c: float = 25.0
    pressure_offset_pa: float = 30.0  # uncalibrated absolute offset, 1σ (~2.5 m; paper saw 3 m)
    pressure_drift_rate_pa_per_h: float = 50.0  # weather: drift rate σ (±0.5 hPa/h) ...
    pressure_drift_corr_time_s: float = 3600.0  # ... wandering slowly (Gauss-Markov), integrated
    # BME280 temperature
    temp_step_c: float = 0.01
    temp_offset_c: float = 0.5  # ± bound; one value per ride, drawn uniformly
    temp_noise_c: float = 0.01
    # GNSS receiver
    gnss_rate_hz: float = 1.0  # fixes; NaN between fixes (not held: a held value is no fix)
    gnss_h_noise_per_pdop_m: float = 1.25  # horizontal σ per axis = 1.25 m · pDOP (2.5 m at pDOP 2)
    gnss_v_factor: float = 3.0  # vertical σ = 3 × horizontal σ
    gnss_corr_time_s: float = 10.0  # errors are first-order Gauss-Markov, not white
    pdop_min: float = 1.5
    pdop_max: float = 4.0  # open sky
    pdop_corr_time_s: float = 120.0
    pdop_step: float = 0.1  # DBC GnssPdop
    gnss_speed_noise_mps: float = 0.1  # GNSS velocity σ; course noise = atan(σ/v)
    course_min_speed_mps: float = 0.5  # below: no course (NaN)
    course_step_deg: float = 0.1
    # pedals (DBC 0.004 steps)
    pedal_step: float = 0.004


DEFAULT_NOISE = SensorNoise()


def quantize(x: np.ndarray, step: float) -> np.ndarray:
    """Round to the nearest multiple of `step` (NaN stays NaN)."""
    return np.round(np.asarray(x, dtype=np.float64) / step) * step


def gauss_markov(n: int, dt: np.ndarray | float, tau_s: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary first-order Gauss-Markov sequence (AR(1)) with std `sigma` and time constant tau.

    `dt` may vary per step (irregular sampling): x_k = φ x_{k-1} + sqrt(1 - φ²) σ w, φ = exp(-dt/τ).
    """
    out = np.empty(n)
    if n == 0:
        return out
    dts = np.broadcast_to(np.asarray(dt, dtype=np.float64), (max(n - 1, 0),))
    phi = np.exp(-dts / tau_s)
    w = rng.standard_normal(n)
    out[0] = sigma * w[0]
    scale = sigma * np.sqrt(1.0 - phi * phi)
    for k in range(1, n):
        out[k] = phi[k - 1] * out[k - 1] + scale[k - 1] * w[k]
    return out


def weather_drift(t_s: np.ndarray, rate_sigma_per_h: float, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """Slow drift starting at 0: the integral of a Gauss-Markov rate (σ per hour, time constant τ).

    Integrating a slowly wandering rate keeps the drift smooth at the second scale, as the
    weather is, while it still wanders like a random walk over hours: std after T is
    σ·sqrt(2τ²(T/τ − 1 + e^(−T/τ))) per hour of rate, ≈ 0.86·σ·1 h for T = τ = 1 h.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    n = t_s.size
    if n == 0:
        return np.zeros(0)
    dt = np.maximum(np.diff(t_s), 0.0)
    rate = gauss_markov(n, dt, tau_s, rate_sigma_per_h / 3600.0, rng)  # per second
    return np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)))


def gnss_fix_mask(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """True on the first sample of each receiver period (a 1 Hz receiver on a 10 Hz log)."""
    slot = np.floor(np.asarray(t_s) * rate_hz + 1e-9)
    mask = np.ones(slot.size, dtype=bool)
    mask[1:] = slot[1:] != slot[:-1]
    return mask


def apply_sensor_noise(
    columns: dict[str, np.ndarray],
    rng: np.random.Generator,
    params: SensorNoise = DEFAULT_NOISE,
    *,
    wheel_radius_m: float,
) -> dict[str, np.ndarray]:
    """Noisy, quantized copies of the true telemetry columns; unknown columns copied as they are.

    `wheel_radius_m` is the vehicle's (its profile's `wheel_radius_m`, e.g. `Model.wheel_radius`):
    the wheel encoders quantize rad/s, so the speed's step and noise scale with it.

    GNSS columns (lat_deg, lon_deg, gnss_alt_m, pdop, heading_deg as GNSS course) hold values
    only on fixes (1 Hz) and NaN between. pDOP is drawn as a slow process in [1.5, 4] and sets
    the position noise. `elevation_m` (an outside profile, not a sensor) is kept.
    """
    p = params
    out = {k: np.array(v, dtype=np.float64, copy=True) for k, v in columns.items()}
    t = out.get("t_s")
    n = len(t) if t is not None else len(next(iter(out.values()), []))
    if n == 0:
        return out
    if t is None:
        t = np.arange(n, dtype=np.float64)

    if "speed_mps" in out:
        v = out["speed_mps"]
        omega = v / wheel_radius_m
        wheels = []
        for _ in range(2):
            w = omega + p.wheel_speed_noise_rad_s * rng.standard_normal(n)
            w = quantize(w, p.wheel_speed_step_rad_s)
            wheels.append(np.where(v < p.standstill_mps, 0.0, w))  # no encoder pulses: reads 0
        out["speed_mps"] = np.maximum(0.5 * (wheels[0] + wheels[1]) * wheel_radius_m, 0.0)

    if "battery_voltage_v" in out:
        x = out["battery_voltage_v"] + p.voltage_noise_v * rng.standard_normal(n)
        out["battery_voltage_v"] = quantize(x, p.voltage_step_v)
    if "battery_current_a" in out:
        x = out["battery_current_a"] + p.current_noise_a * rng.standard_normal(n)
        out["battery_current_a"] = quantize(x, p.current_step_a)
    if "soc_pct" in out:
        out["soc_pct"] = np.clip(quantize(out["soc_pct"], p.soc_step_pct), 0.0, 100.0)

    temp_true = out.get("ambient_temp_c")
    if "pressure_pa" in out:
        coeff = rng.uniform(-p.pressure_temp_coeff_pa_per_k, p.pressure_temp_coeff_pa_per_k)
        offset = p.pressure_offset_pa * rng.standard_normal()
        drift = weather_drift(t, p.pressure_drift_rate_pa_per_h, p.pressure_drift_corr_time_s, rng)
        temp = temp_true if temp_true is not None else np.full(n, p.pressure_temp_ref_c)
        x = (
            out["pressure_pa"]
            + offset
            + drift
            + coeff * (temp - p.pressure_temp_ref_c)
            + p.pressure_noise_pa * rng.standard_normal(n)
        )
        out["pressure_pa"] = quantize(x, p.pressure_step_pa)
    if temp_true is not None:
        offset = rng.uniform(-p.temp_offset_c, p.temp_offset_c)
        x = temp_true + offset + p.temp_noise_c * rng.standard_normal(n)
        out["ambient_temp_c"] = quantize(x, p.temp_step_c)

    for name in ("accel_pedal", "brake_pedal"):
        if name in out:
            out[name] = np.clip(quantize(out[name], p.pedal_step), 0.0, 1.0)

    gnss_cols = [c for c in ("lat_deg", "lon_deg", "gnss_alt_m", "pdop", "heading_deg") if c in out]
    if gnss_cols:
        v_true = np.asarray(columns["speed_mps"], dtype=np.float64) if "speed_mps" in columns else None
        _gnss(out, t, v_true, rng, p)
    return out


def _gnss(
    out: dict[str, np.ndarray], t: np.ndarray, v_true: np.ndarray | None, rng: np.random.Generator, p: SensorNoise
) -> None:
    """Position, altitude, pDOP and course at the receiver rate; NaN between fixes."""
    fix = gnss_fix_mask(t, p.gnss_rate_hz)
    tf = t[fix]
    m = tf.size
    dtf = np.diff(tf) if m > 1 else np.zeros(0)
    # pDOP: a slow process mapped smoothly into (pdop_min, pdop_max)
    z = gauss_markov(m, dtf, p.pdop_corr_time_s, 1.0, rng)
    mid = 0.5 * (p.pdop_max + p.pdop_min)
    half = 0.5 * (p.pdop_max - p.pdop_min)
    pdop = np.clip(quantize(mid + half * np.tanh(z), p.pdop_step), p.pdop_min, p.pdop_max)
    sigma_h = p.gnss_h_noise_per_pdop_m * pdop
    e_n = gauss_markov(m, dtf, p.gnss_corr_time_s, 1.0, rng) * sigma_h
    e_e = gauss_markov(m, dtf, p.gnss_corr_time_s, 1.0, rng) * sigma_h
    e_u = gauss_markov(m, dtf, p.gnss_corr_time_s, 1.0, rng) * sigma_h * p.gnss_v_factor

    def fill(name: str, values: np.ndarray) -> None:
        col = np.full(t.size, np.nan)
        col[fix] = values
        out[name] = col

    if "lat_deg" in out and "lon_deg" in out:
        lat = out["lat_deg"][fix]
        lon = out["lon_deg"][fix]
        lat_n, lon_n = from_local_m(e_e, e_n, lat, lon)
        fill("lat_deg", np.round(lat_n, 7))
        fill("lon_deg", np.round(lon_n, 7))
    if "gnss_alt_m" in out:
        fill("gnss_alt_m", np.round(out["gnss_alt_m"][fix] + e_u, 1))
    if "pdop" in out or "lat_deg" in out:
        fill("pdop", pdop)
    if "heading_deg" in out:
        v = v_true[fix] if v_true is not None else np.full(m, np.inf)
        sigma_deg = np.degrees(np.arctan2(p.gnss_speed_noise_mps, np.maximum(v, 1e-6)))
        course = out["heading_deg"][fix] + sigma_deg * rng.standard_normal(m)
        course = np.mod(quantize(course, p.course_step_deg), 360.0)
        course = np.where(v < p.course_min_speed_mps, np.nan, course)
        fill("heading_deg", course)


__all__ = ["DEFAULT_NOISE", "SensorNoise", "apply_sensor_noise", "gauss_markov", "gnss_fix_mask", "quantize"]
