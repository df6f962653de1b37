"""The BMW i3's road load from the motor-torque log of the 27 shared TUM trips against Argonne's dynamometer
targets (README of ../shared/data: A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)² at 1443 kg).

The numbers are docs/roadload.md's (bench/study_roadload.py prints them); the assertions are the findings stated
there, each against its bootstrap-by-trip σ, so that a change in the analysis that moves them fails here. For speed
the slope is the logged elevation profile's (the study fuses the accelerometer in too, ~20x slower to prepare);
the curves agree within 2 N at 60 and 120 km/h, f0 moves by 0.6σ."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from biro_core import roadload as rl
from biro_core.fit import fit_resistance_temp, voltage_steps
from biro_core.importers import import_ride
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.ride import prepare_ride

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "realdata"))
from i3_trips import SUMMER, WINTER  # noqa: E402

ARGONNE = {"f0_n": 105.0, "f1_n_s_per_m": 6.6, "f2_n_s2_per_m2": 0.2604}
pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def prepared() -> dict:
    env = os.environ.get("BIRO_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    if not (base / "bmw_i3_tum").is_dir():
        pytest.skip(f"real data absent: set BIRO_REAL_DATA (looked in {base})")
    prof = load_profile("bmw_i3")
    out = {}
    for trip in SUMMER + WINTER:
        tel = import_ride(base / "bmw_i3_tum" / f"{trip}.csv.gz", "tum-bmw-i3").telemetry
        del tel.columns["accel_long_mps2"]  # slope from elevation_m alone (see the docstring)
        out[trip] = prepare_ride(tel, prof)
    return out


@pytest.fixture(scope="module")
def loads(prepared) -> dict[str, rl.SteadyLoad]:
    prof = load_profile("bmw_i3")
    return {trip: rl.steady_load(ride, prof, trip) for trip, ride in prepared.items()}


def test_cold_pack_resistance_predicted_from_the_summer_trips(prepared):
    """R_i(T) (battery_resistance_temp) fitted on the summer trips' 1-s voltage steps (cells at 17-32 °C) predicts
    the winter trips' (5-20 °C) better than one constant R_i does, trip by trip: docs/roadload.md §3, where the
    27 trips give B = 2977 ± 15 K."""
    steps = {trip: voltage_steps(ride) for trip, ride in prepared.items()}
    fit = fit_resistance_temp(Model(load_profile("bmw_i3")), [steps[t] for t in SUMMER])
    assert fit.delta_bic < -10
    assert 2000.0 < fit.activation_k < 4500.0  # E_a 17-37 kJ/mol: a Li-ion pulse resistance
    better = [fit.rms_on(steps[t], temperature=True) < 0.8 * fit.rms_on(steps[t], temperature=False) for t in WINTER]
    assert sum(better) >= len(WINTER) - 2, better


def _argonne(speed_mps):
    return rl.basis(np.asarray(speed_mps)) @ np.array([ARGONNE[c] for c in rl.COEFFS])


def test_summer_road_load_against_argonne(loads):
    fit = rl.fit_steady([loads[t] for t in SUMMER], n_boot=200)
    c, sd = fit.coeffs, fit.sigma_boot
    assert fit.seconds > 2 * 3600  # hours of steady driving, not a handful of stretches
    assert fit.corr_boot[0, 1] < -0.9  # f0 and f1 trade against each other: compare the curve, not the terms
    assert abs(c["f2_n_s2_per_m2"] - ARGONNE["f2_n_s2_per_m2"]) < sd["f2_n_s2_per_m2"]  # C agrees within 1σ
    assert c["f0_n"] - ARGONNE["f0_n"] > sd["f0_n"]  # a larger constant term (town driving, drive-train drag) ...
    assert c["f1_n_s_per_m"] < ARGONNE["f1_n_s_per_m"]  # ... traded against the linear one
    v = np.array([60.0, 120.0]) / 3.6
    ours, sigma, ref = fit.force_n(v), fit.force_sigma_n(v), _argonne(v)
    assert abs(ours[0] - ref[0]) < 3 * sigma[0]  # at 60 km/h: −8 %, 2σ
    assert ref[1] - ours[1] > 3 * sigma[1]  # at 120 km/h the real summer road is ~24 % below the target (5σ)


def test_all_trips_meet_argonne_at_town_speed_and_winter_costs_two_percent_per_kelvin(loads):
    fit = rl.fit_steady(list(loads.values()), n_boot=200)
    v = np.array([60.0]) / 3.6
    assert abs(fit.force_n(v)[0] - _argonne(v)[0]) < 2 * fit.force_sigma_n(v)[0]
    warm = rl.fit_steady([loads[t] for t in SUMMER if loads[t].ambient_c >= 18.0], n_boot=0)
    cold = rl.cold_factor(list(loads.values()), warm)
    assert cold.per_kelvin > 3 * cold.sigma  # the cold road load is real, measured without the battery
    assert 0.01 < cold.per_kelvin < 0.035  # ~2 %/K (5.6 °C winter trips: road load ×1.3)
