"""Road load from a motor-torque log (`biro_core.roadload`) against steady-speed trips written here.

Truth is independent of the fit: the torque each sample needs is written below from the force balance
T = r/i · (f0·cos α + f1·v + f2·v² + m·g·sin α + J·m·dv/dt), with known f0, f1, f2 (not Argonne's), a
known grade and white torque noise; the fit sees only the speed, the slope (as `biro elevation` writes it)
and the noisy torque."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biro_core import roadload as rl
from biro_core.errors import BiroInputError
from biro_core.profile import load_profile
from biro_core.ride import prepare_ride
from biro_core.telemetry import telemetry_from_columns

PROFILE = load_profile("bmw_i3")
TRUTH = {"f0_n": 130.0, "f1_n_s_per_m": 3.0, "f2_n_s2_per_m2": 0.30}
G = 9.81
HOLDS_KMH = (25, 40, 55, 70, 85, 100, 115, 130)


def steady_trip(seed: int, hold_s: float = 40.0, ramp_s: float = 8.0, dt: float = 0.1, noise_nm: float = 3.0):
    """Speed held at each of HOLDS_KMH on its own grade (−1.5 … +1.5 %), cosine ramps between."""
    rng = np.random.default_rng(seed)
    mass = PROFILE.vehicle["mass_kg"] + 80.0
    j = PROFILE.effect_values("inertia")["rotating_mass_factor"]
    gear = PROFILE.effect_values("drive_map")["gear_ratio"]
    radius = PROFILE.vehicle["wheel_radius_m"]
    ts, vs, acc, grades = [], [], [], []
    t0, v_prev = 0.0, 0.0
    for v_kmh in HOLDS_KMH:
        v1 = v_kmh / 3.6
        tr = np.arange(0.0, ramp_s, dt)
        ts.append(t0 + tr)
        vs.append(v_prev + (v1 - v_prev) * 0.5 * (1 - np.cos(math.pi * tr / ramp_s)))
        acc.append((v1 - v_prev) * 0.5 * math.pi / ramp_s * np.sin(math.pi * tr / ramp_s))
        grades.append(np.zeros(tr.size))
        th = np.arange(0.0, hold_s, dt)
        ts.append(t0 + ramp_s + th)
        vs.append(np.full(th.size, v1))
        acc.append(np.zeros(th.size))
        grades.append(np.full(th.size, rng.uniform(-0.015, 0.015)))
        t0 += ramp_s + hold_s
        v_prev = v1
    t, v, a, slope = (np.concatenate(x) for x in (ts, vs, acc, grades))
    alpha = np.arctan(slope)
    force = (TRUTH["f0_n"] * np.cos(alpha) + TRUTH["f1_n_s_per_m"] * v + TRUTH["f2_n_s2_per_m2"] * v * v
             + mass * G * np.sin(alpha) + j * mass * a)
    torque = force * radius / gear + rng.normal(0.0, noise_nm, t.size)
    cols = {"t_s": t, "speed_mps": v, "battery_voltage_v": np.full(t.size, 360.0),
            "battery_current_a": force * v / 360.0 + 2.0, "slope": slope, "ambient_temp_c": np.full(t.size, 22.0),
            "motor_torque_nm": torque}
    tel = telemetry_from_columns(cols, {"vehicle": "bmw_i3", "crew_mass_kg": "80"})
    return prepare_ride(tel, PROFILE)


@pytest.fixture(scope="module")
def loads():
    return [rl.steady_load(steady_trip(seed), PROFILE, f"trip{seed}") for seed in range(6)]


def test_known_f0_f1_f2_are_recovered_within_their_bootstrap_sigma(loads):
    fit = rl.fit_steady(loads, n_boot=100)
    for name, truth in TRUTH.items():
        got, sigma = fit.coeffs[name], fit.sigma_boot[name]
        assert sigma > 0
        assert abs(got - truth) < 3 * sigma + 1e-9, (name, got, sigma)
    assert fit.coeffs["f0_n"] == pytest.approx(TRUTH["f0_n"], abs=15.0)
    assert fit.coeffs["f1_n_s_per_m"] == pytest.approx(TRUTH["f1_n_s_per_m"], abs=1.0)
    assert fit.coeffs["f2_n_s2_per_m2"] == pytest.approx(TRUTH["f2_n_s2_per_m2"], abs=0.02)
    # the whole curve: within 2 % from 30 to 130 km/h
    speeds = np.array([30.0, 80.0, 130.0]) / 3.6
    truth_f = TRUTH["f0_n"] + TRUTH["f1_n_s_per_m"] * speeds + TRUTH["f2_n_s2_per_m2"] * speeds**2
    np.testing.assert_allclose(fit.force_n(speeds), truth_f, rtol=0.02)
    # the ramps (|dv/dt| up to 1.5 m/s²) were left out: only held samples enter
    assert all(np.all(np.abs(s.force_n - np.median(s.force_n)) < 2000) for s in loads)
    assert sum(s.seconds for s in loads) < 6 * len(HOLDS_KMH) * 40.5


def test_fixed_f1_and_mass_scaling(loads):
    fit = rl.fit_steady(loads, free=("f0_n", "f2_n_s2_per_m2"), fixed={"f1_n_s_per_m": 3.0}, n_boot=20)
    assert fit.value("f1_n_s_per_m") == 3.0 and "f1_n_s_per_m" not in fit.coeffs
    assert fit.coeffs["f0_n"] == pytest.approx(TRUTH["f0_n"], abs=8.0)
    assert rl.at_mass(100.0, 1250.0, 1500.0) == pytest.approx(120.0)


def test_a_ride_without_torque_is_refused_naming_the_column():
    ride = steady_trip(0)
    del ride.telemetry.columns["motor_torque_nm"]
    with pytest.raises(BiroInputError, match="motor_torque_nm"):
        rl.steady_load(ride, PROFILE, "no torque")
