"""A virtual out-and-back drive over real terrain, with sensors as noisy as the Biro's.

Ground truth is the DEM itself (bilinear) along a route laid on a tile; the sensors are simulated
with a physics model that is *not* the estimator's: the barometer follows the ISA lapse-rate
formula (the fusion uses the isothermal hypsometric layer formula), with BME280 noise (0.2 Pa RMS),
its ±1.5 Pa/K temperature coefficient and a weather drift; GNSS has pDOP-scaled, time-correlated
(Gauss-Markov) horizontal and vertical errors and a garage dropout at both ends. Used by the
tests, the benchmark and the Fig. 9 demo — never by the fusion itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biro_core.atmosphere import G0, ISA_LAPSE_K_PER_M, ZERO_C_K, pressure_isa
from biro_core.geo import from_local_m
from biro_core.sensors import gauss_markov

# A ~3 km route north-east of the Bayreuth reference point (49.949784, 11.57517): (heading °, metres).
BAYREUTH_START = (49.9498, 11.5752)
BAYREUTH_LEGS = ((30.0, 1200.0), (60.0, 1000.0), (100.0, 800.0))


@dataclass
class VirtualDrive:
    """`columns`: a telemetry ride (contract §1 names); `truth_*`: the same rows' true values."""

    columns: dict[str, np.ndarray]
    truth_altitude_m: np.ndarray
    truth_slope: np.ndarray  # rise over run along travel, positive uphill
    truth_distance_m: np.ndarray  # travelled along the road
    mass_kg: float = 449.0  # Biro 369 kg + 80 kg crew


def route_points(start=BAYREUTH_START, legs=BAYREUTH_LEGS, step_m: float = 0.5):
    """(x along the route in m, lat, lon) every step_m along a polyline of (heading, length) legs."""
    lat0, lon0 = start
    pts_e, pts_n = [0.0], [0.0]
    for head, length in legs:
        pts_e.append(pts_e[-1] + length * math.sin(math.radians(head)))
        pts_n.append(pts_n[-1] + length * math.cos(math.radians(head)))
    seg = np.hypot(np.diff(pts_e), np.diff(pts_n))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    x = np.arange(0.0, cum[-1], step_m)
    e = np.interp(x, cum, pts_e)
    nn = np.interp(x, cum, pts_n)
    lat, lon = from_local_m(e, nn, lat0, lon0)
    return x, lat, lon


def virtual_drive(
    dem,
    seed: int = 0,
    rate_hz: float = 10.0,
    v_cruise: float = 11.0,
    drift_pa_per_h: float = 50.0,
    temp_coeff_pa_per_k: float = 1.5,
    garage_s: float = 60.0,
    include_profile: bool = False,
    accel_bias_mps2: float | None = None,
    profile_step_m: float = 25.0,
) -> VirtualDrive:
    """Out-and-back ride on the route with stops; GNSS columns filled at 1 Hz, NaN between.

    `include_profile`: an outside profile (`elevation_m`), the terrain every `profile_step_m`,
    linearly interpolated between, metre-rounded (a route planner's; 500 m is a coarse one).
    `accel_bias_mps2`: adds a longitudinal accelerometer (`accel_long_mps2`) with this mounting bias,
    reading dv/dt + g·sin α + the body's pitch on braking and accelerating + vibration noise."""
    rng = np.random.default_rng(seed)
    xr, lat_r, lon_r = route_points()
    h_r = dem.lookup(lat_r, lon_r)
    if not np.isfinite(h_r).all():
        raise ValueError("route leaves the DEM tile")
    dhdx = np.gradient(h_r, xr)
    L = float(xr[-1])
    stops = [700.0, 1900.0, L, L + 1300.0]  # traffic lights, the U-turn, one more light on return
    dt = 1.0 / rate_hz

    # kinematics: garage standstill, then drive with stops; pos = along-road progress (out, back)
    t_list, s_list, v_list = [], [], []
    t, s, v = 0.0, 0.0, 0.0
    wait = garage_s
    next_stop = 0
    end = 2 * L
    while True:
        t_list.append(t)
        s_list.append(s)
        v_list.append(v)
        if s >= end - 0.05:
            if wait <= -30.0:
                break  # back in the garage, 30 s standing before the log ends
            wait -= dt
            v = 0.0
            t += dt
            continue
        if wait > 0:
            wait -= dt
            v = 0.0
        else:
            target = v_cruise * (0.85 + 0.15 * math.sin(t / 23.0))
            s_stop = stops[next_stop] if next_stop < len(stops) else end
            remain = s_stop - s
            target = min(target, math.sqrt(max(2 * 1.2 * max(remain - 0.3, 0.0), 0.0)))
            a = float(np.clip((target - v) / 1.5, -2.0, 1.0))
            v = max(v + a * dt, 0.0)
            s += v * dt
            if remain < 0.5 and v < 0.3:
                s = max(s, s_stop)
                v = 0.0
                next_stop += 1
                wait = 20.0 if s_stop != L else 15.0
        t += dt
    t_s = np.array(t_list)
    road = np.array(s_list)
    speed = np.array(v_list)
    n = len(t_s)

    # horizontal position on the route (x, folded for the way back) and true values
    x = np.where(road <= L, road, 2 * L - road)
    x = np.clip(x, 0, L)
    going = road <= L
    h = np.interp(x, xr, h_r)
    g = np.interp(x, xr, dhdx)
    slope = np.where(going, g, -g)
    lat = np.interp(x, xr, lat_r)
    lon = np.interp(x, xr, lon_r)

    # barometer (ISA lapse-rate atmosphere, BME280 errors) and thermometer
    T = 8.0 + 1.5 * t_s / t_s[-1] - ISA_LAPSE_K_PER_M * (h - h[0])  # °C, warming slowly, colder uphill
    p_sl = 101_325.0 - drift_pa_per_h * t_s / 3600.0 + np.cumsum(rng.standard_normal(n)) * 0.02
    T_sl = T + ZERO_C_K + ISA_LAPSE_K_PER_M * h
    p_true = pressure_isa(h, T_sl, p_sl)
    pressure = p_true + rng.normal(0, 0.2, n) + temp_coeff_pa_per_k * (T - T[0])
    temp_meas = np.round(T + rng.normal(0, 0.05, n), 2)

    # GNSS: 1 Hz, pDOP path, time-correlated errors, garage dropout
    fix = np.zeros(n, bool)
    fix[np.flatnonzero(np.diff(np.floor(t_s), prepend=-1.0) > 0)] = True
    pdop = 2.0 + 0.6 * np.sin(t_s / 97.0) + 0.3 * np.sin(t_s / 13.0)
    pdop[(t_s > 0.45 * t_s[-1]) & (t_s < 0.5 * t_s[-1])] = 5.5  # an urban canyon: acceptable
    in_garage = (road <= 0.01) | (road >= end - 0.05)
    pdop[in_garage] = 9.5
    leaving = (road > 0.01) & (road < 40.0)
    pdop[leaving] = 4.5
    sig_h = 0.8 * pdop
    sig_v = 2.0 * pdop
    en = gauss_markov(n, dt, 40.0, 1.0, rng) * sig_h
    nn = gauss_markov(n, dt, 40.0, 1.0, rng) * sig_h
    vv = gauss_markov(n, dt, 40.0, 1.0, rng) * sig_v
    garage_err = in_garage * 25.0 * np.sin(t_s / 7.0)  # the "randomly changing curve" of Fig. 9
    lat_g, lon_g = from_local_m(en, nn + garage_err, lat, lon)
    alt_g = h + vv + 2.0 * garage_err
    nofix = (t_s < 40.0) | (t_s > t_s[-1] - 15.0)
    for arr in (lat_g, lon_g, alt_g, pdop):
        arr[~fix | nofix] = np.nan
    cols = {
        "t_s": np.round(t_s, 3),
        "speed_mps": np.round(np.maximum(speed + rng.normal(0, 0.03, n) * (speed > 0), 0), 3),
        # the fusion does not read the battery; constants keep the file a valid contract ride
        "battery_voltage_v": np.full(n, 48.0),
        "battery_current_a": np.full(n, 10.0),
        "pressure_pa": np.round(pressure, 2),
        "ambient_temp_c": temp_meas,
        "lat_deg": lat_g,
        "lon_deg": lon_g,
        "gnss_alt_m": np.round(alt_g, 1),
        "pdop": np.round(pdop, 1),
    }
    if include_profile:
        # a route planner's profile: the terrain every profile_step_m, interpolated, metre-rounded
        knots = np.arange(0.0, L + profile_step_m, profile_step_m)
        prof = np.round(np.interp(x, knots, np.interp(knots, xr, h_r)) + 0.8, 0)
        cols["elevation_m"] = prof
    if accel_bias_mps2 is not None:
        dvdt = np.gradient(speed, t_s)
        sin_a = np.sin(np.arctan(slope))
        pitch = -0.008 * dvdt  # rad: the body dips nose-down braking, up accelerating (0.008 rad per m/s²)
        noise = rng.normal(0.0, 0.05, n) + gauss_markov(n, dt, 2.0, 0.02, rng)
        cols["accel_long_mps2"] = np.round(dvdt + G0 * (sin_a + pitch) + accel_bias_mps2 + noise, 3)
    return VirtualDrive(cols, h, slope, road)


def grade_energy_uphill(
    slope: np.ndarray, speed: np.ndarray, t_s: np.ndarray, mass_kg: float, g: float = G0
) -> float:
    """∫ m·g·sin α·v dt over the uphill parts only (J): the energy lifted against gravity.

    The signed integral of an out-and-back ride is ~0 by construction, so it says nothing about
    slope quality; the uphill part is what a wrong slope distorts.
    """
    sin_a = np.sin(np.arctan(slope))
    p = mass_kg * g * np.maximum(sin_a, 0.0) * speed
    dt = np.diff(t_s, prepend=t_s[0])
    return float(np.sum(p * dt))
