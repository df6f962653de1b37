"""The catalog's `cold_aux_load` (issue 12, item 5): its physics against the analytic value on numpy, floats
and CasADi, and the diagnosis naming it when it is planted in simulated rides at different temperatures."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.cycles import ece15
from biro_core.diagnose import diagnose, diagnose_rides, judge_inputs
from biro_core.effects import CATALOG, RideState, parse_effect_spec
from biro_core.model import Model
from biro_core.ops import CASADI, NUMPY, SCALAR
from biro_core.ride import prepare_ride
from biro_core.simulate import simulate, telemetry_columns
from biro_core.telemetry import telemetry_from_columns

W_PER_K = 40.0


def test_power_is_k_times_the_kelvins_below_the_reference_on_every_ops():
    eff = CATALOG["cold_aux_load"]()
    p = {"w_per_kelvin": W_PER_K, "ref_temp_c": 20.0}
    # 5 °C: 15 K below 20 °C → 600 W; 25 °C → nothing; unknown temperature → nothing
    temps = np.array([278.15, 293.15, 298.15, 263.15])
    got = eff.aux_power_w(p, RideState(speed=0.0, accel=0.0, slope=0.0, ambient_temp_k=temps), NUMPY)
    np.testing.assert_allclose(got, [600.0, 0.0, 0.0, 1200.0])
    assert eff.aux_power_w(p, RideState(0.0, 0.0, 0.0, ambient_temp_k=278.15), SCALAR) == pytest.approx(600.0)
    assert eff.aux_power_w(p, RideState(0.0, 0.0, 0.0), NUMPY) == 0.0
    ca = pytest.importorskip("casadi")
    tk = ca.MX.sym("T")
    fn = ca.Function("p", [tk], [eff.aux_power_w(p, RideState(0.0, 0.0, 0.0, ambient_temp_k=tk), CASADI)])
    assert float(fn(278.15)) == pytest.approx(600.0) and float(fn(300.0)) == 0.0
    spec = parse_effect_spec("cold_aux_load:w_per_kelvin=40")
    assert spec.values == {"w_per_kelvin": 40.0}


def test_the_battery_delivers_exactly_that_power_more():
    sim = simulate(Model("biro"), ece15(), ambient_temp_c=5.0)
    base = Model("biro").evaluate(sim.inputs)
    cold = Model("biro").with_effect("cold_aux_load", {"w_per_kelvin": W_PER_K}).evaluate(sim.inputs)
    duration = sim.t_s[-1] - sim.t_s[0]
    assert cold.battery_energy_j - base.battery_energy_j == pytest.approx(600.0 * duration, rel=1e-6)


def _ride(temp_c: float, seed: int):
    """A simulated ECE-15 ride at `temp_c` with cold_aux_load planted, sensor noise on."""
    from biro_core.sensors import apply_sensor_noise

    planted = Model("biro").with_effect("cold_aux_load", {"w_per_kelvin": W_PER_K})
    sim = simulate(planted, ece15(), ambient_temp_c=temp_c)
    cols = apply_sensor_noise(telemetry_columns(sim), np.random.default_rng(seed), wheel_radius_m=planted.wheel_radius)
    tel = telemetry_from_columns(cols, {"vehicle": "biro", "crew_mass_kg": "80"})
    return prepare_ride(tel, Model("biro").profile)


def test_diagnosis_across_rides_names_it_and_one_ride_says_why_it_cannot():
    rides = [(f"T{t:g}", _ride(t, seed)) for seed, t in enumerate((-2.0, 4.0, 10.0, 16.0))]
    ranked = diagnose_rides(rides, Model("biro"), names=["aux_load", "cold_aux_load"])
    top = ranked[0]
    assert top.effect == "cold_aux_load" and top.significant, [(c.effect, c.significant, c.reason) for c in ranked]
    assert top.params["w_per_kelvin"] == pytest.approx(W_PER_K, rel=0.15)
    # one value for all four rides: aux_load must be a compromise, worse held out
    aux = next(c for c in ranked if c.effect == "aux_load")
    assert aux.heldout_gain < top.heldout_gain
    # a single ride at one temperature cannot tell it from aux_load, and the diagnosis says so
    name, ride = rides[0]
    why = judge_inputs(ride, "cold_aux_load")
    assert "cannot be told from aux_load on one ride" in why
    cand = next(c for c in diagnose(ride, Model("biro")).candidates if c.effect == "cold_aux_load")
    assert not cand.judged and "aux_load" in cand.reason
