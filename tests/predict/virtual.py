"""Virtual rides with known truth for the predictor's tests: a kinematic stop-and-go driver on a hilly road.

The driver (not the predictor's `plan_drive`) accelerates at ACCEL, cruises, brakes at BRAKE to a stop
at every stop line, waits, and goes on; the battery power is the physics model's for that drive plus a
known extra load (a heater from a known time) plus white noise. So every energy is known exactly.
"""

from __future__ import annotations

import numpy as np

from biro_core.atmosphere import ZERO_C_K
from biro_core.model import Model, RideInputs
from biro_core.numerics import integrate
from biro_core.profile import load_profile
from biro_core.routefile import RouteFile
from biro_core.telemetry import Telemetry, telemetry_from_columns

ACCEL, BRAKE, DT = 1.0, 1.2, 0.5
PROFILE = "bmw_i3"


def model() -> Model:
    return Model(load_profile(PROFILE))


def elevation(d: np.ndarray) -> np.ndarray:
    return 500.0 + 12.0 * np.sin(2 * np.pi * d / 2500.0)


def drive(length_m: float, cruise_mps: float, stop_every_m: float, dwell_s: float, rng: np.random.Generator):
    """(t, v, a, d) of the kinematic driver on DT steps: per leg between stop lines a trapezoid in speed
    (ACCEL up to the leg's speed, cruise, BRAKE to the stop line), then a wait of dwell_s."""
    ends = np.append(np.arange(stop_every_m, length_m - 1.0, stop_every_m), length_m)
    knots_t, knots_v = [0.0], [0.0]
    start = 0.0
    for k, end in enumerate(ends):
        leg = end - start
        v = cruise_mps * rng.uniform(0.9, 1.1)
        v = min(v, np.sqrt(2.0 * leg / (1.0 / ACCEL + 1.0 / BRAKE)))
        t_a, t_b = v / ACCEL, v / BRAKE
        t_c = (leg - 0.5 * v * t_a - 0.5 * v * t_b) / v
        t0 = knots_t[-1]
        knots_t += [t0 + t_a, t0 + t_a + t_c, t0 + t_a + t_c + t_b]
        knots_v += [v, v, 0.0]
        if k < ends.size - 1:
            knots_t.append(knots_t[-1] + dwell_s)
            knots_v.append(0.0)
        start = end
    t = np.arange(0.0, knots_t[-1], DT)
    v = np.interp(t, knots_t, knots_v)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    return t, v, np.gradient(v, t), d


def virtual_ride(seed: int, length_m: float = 5000.0, cruise_mps: float = 12.0, stop_every_m: float = 700.0,
                 dwell_s: float = 15.0, temp_c: float = 10.0, heater_w: float = 0.0, heater_from_s: float = 0.0,
                 noise_w: float = 400.0, base_aux_w: float = 300.0) -> Telemetry:
    """A virtual ride as telemetry (V·I, speed, elevation, temperature), energies known."""
    rng = np.random.default_rng(seed)
    t, v, a, d = drive(length_m, cruise_mps, stop_every_m, dwell_s, rng)
    z = elevation(d)
    slope = 12.0 * 2 * np.pi / 2500.0 * np.cos(2 * np.pi * d / 2500.0)  # d(elevation)/d(distance)
    m = model()
    inputs = RideInputs(t_s=t, speed=v, accel=a, slope=np.clip(slope, -0.3, 0.3), crew_mass_kg=80.0,
                        ambient_temp_k=np.full(t.size, temp_c + ZERO_C_K), soc0=0.8)
    ev = m.evaluate(inputs)
    extra = base_aux_w + np.where(t >= heater_from_s, heater_w, 0.0) if heater_w else np.full(t.size, base_aux_w)
    power = ev.battery_power + extra + rng.normal(0.0, noise_w, t.size)
    volt = ev.voltage
    cols = {"t_s": t, "speed_mps": v, "battery_voltage_v": volt, "battery_current_a": power / volt,
            "elevation_m": z, "ambient_temp_c": np.full(t.size, temp_c), "soc_pct": np.full(t.size, 80.0)}
    meta = {"vehicle": PROFILE, "crew_mass_kg": "80", "start_utc": "2026-01-15T07:40:00+00:00",
            "ride_id": f"virtual-{seed}"}
    return telemetry_from_columns(cols, meta, source=f"virtual-{seed}")


def measured_energy_j(tel: Telemetry) -> float:
    c = tel.columns
    return integrate(c["battery_voltage_v"] * c["battery_current_a"], c["t_s"])


def route_of(length_m: float, step_m: float = 20.0, limit_mps: float | None = None, stop_every_m: float | None = None,
             temp_c: float = 10.0) -> RouteFile:
    d = np.append(np.arange(0.0, length_m, step_m), length_m)
    cols = {"distance_m": d, "elevation_m": elevation(d)}
    if limit_mps is not None:
        cols["speed_limit_mps"] = np.full(d.size, limit_mps)
    if stop_every_m is not None:
        stop = np.zeros(d.size)
        for s in np.arange(stop_every_m, length_m - 1.0, stop_every_m):
            stop[int(np.argmin(np.abs(d - s)))] = 1.0
        cols["stop"] = stop
    meta = {"vehicle": PROFILE, "crew_mass_kg": "80", "ambient_temp_c": f"{temp_c}", "soc_pct": "80",
            "start_utc": "2026-01-15T07:40:00+00:00"}
    return RouteFile(columns=cols, meta=meta, source="virtual route")
