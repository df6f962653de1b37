"""The controller's physics is the model's: same forces, same J·m, effects added to the profile show up."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from biro_core.effects import RideState
from biro_core.model import Model
from biro_core.mpc.boxqp import solve_box_qp
from biro_core.mpc.physics import Conditions, MpcPhysics
from biro_core.ops import NUMPY


def test_resist_is_the_models_mechanics_and_eff_mass_is_j_times_m():
    model = Model("biro")
    phys = MpcPhysics(model, Conditions.for_model(model))
    v = np.array([1.0, 5.0, 12.0])
    slope = np.array([0.0, 0.03, -0.05])
    st = RideState(speed=v, accel=np.zeros(3), slope=slope, air_density=phys.cond.air_density)
    truth = model.mechanics(st, 80.0, NUMPY)[4]
    got = [float(phys.resist(a, b)) for a, b in zip(v, slope)]
    np.testing.assert_allclose(got, truth, rtol=1e-12)
    np.testing.assert_allclose(phys.resist_np(v, slope), truth, rtol=1e-12)
    # rolling + aero by hand at 5 m/s level: m·g·C_r + ½ρ·C_a·A·v²
    by_hand = 449.0 * 9.81 * 0.032 + 0.5 * phys.cond.air_density * 0.46 * 1.3 * 25.0
    assert float(phys.resist(5.0, 0.0)) == pytest.approx(by_hand, rel=1e-9)
    assert phys.eff_mass == pytest.approx(1.07 * 449.0, rel=1e-12)


def test_an_effect_added_to_the_model_changes_the_controller():
    base = Model("biro")
    with_aux = base.with_effect("aux_load", {"power_w": 250.0})
    p0 = MpcPhysics(base, Conditions.for_model(base))
    p1 = MpcPhysics(with_aux, Conditions.for_model(with_aux))
    args = (8.0, 0.3, 0.0, 0.8)
    extra = float(p1.cell_power(*args)) - float(p0.cell_power(*args))
    # eq. 6 by hand: V_oc = 12 cells × 4.00 V at 80 %, R_i 0.019 Ω; the cells give V_oc·I
    st = RideState(speed=8.0, accel=0.3, slope=0.0, air_density=p0.cond.air_density, soc=0.8)
    terminal = float(base.point(st, 80.0, NUMPY).terminal_power)

    def cells(p: float) -> float:
        v_oc, r = 48.0, 0.019
        return v_oc * (v_oc - np.sqrt(v_oc**2 - 4 * r * p)) / (2 * r)

    assert extra == pytest.approx(cells(terminal + 250.0) - cells(terminal), rel=1e-9)
    assert extra > 250.0  # more than the terminals see: I²·R_i grows with the load
    assert float(p1.cell_power(*args)) == pytest.approx(float(p1.cell_power_np(*args)), rel=1e-9)


def test_regen_gate_and_force_limit_reach_the_controller():
    model = Model("biro")
    phys = MpcPhysics(model, Conditions.for_model(model))
    hard = -2000.0 / phys.eff_mass  # a deceleration far beyond the 400 N the motors may take
    below, above = float(phys.cell_power(8.0, hard, 0.0, 0.80)), float(phys.cell_power(8.0, hard, 0.0, 0.90))
    assert below < -1000.0  # recuperates ~400 N × 8 m/s less the losses
    assert above == pytest.approx(0.0, abs=1e-9)  # SOC ≥ 85 %: friction brakes only
    gentle = float(phys.cell_power(8.0, -300.0 / phys.eff_mass, 0.0, 0.80))
    assert below < gentle < 0.0  # within the limit it recuperates too, less


def test_box_qp_matches_a_general_bound_constrained_solver():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = 30
        a = rng.normal(size=(n, n))
        h = a @ a.T + 0.05 * np.eye(n)
        g = rng.normal(size=n) * 10.0
        lb, ub = -rng.uniform(0.1, 2.0, n), rng.uniform(0.1, 2.0, n)
        x, act = solve_box_qp(h, g, lb, ub)
        ref = minimize(lambda z, h=h, g=g: 0.5 * z @ h @ z + g @ z, np.zeros(n), jac=lambda z, h=h, g=g: h @ z + g,
                       bounds=list(zip(lb, ub)), method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
        assert 0.5 * x @ h @ x + g @ x == pytest.approx(ref.fun, rel=1e-6, abs=1e-6)
        assert np.all(x >= lb - 1e-12) and np.all(x <= ub + 1e-12)
        assert np.all(x[act < 0] == lb[act < 0]) and np.all(x[act > 0] == ub[act > 0])


def test_a_cold_pack_costs_the_plan_more_through_the_models_own_resistance():
    # battery_resistance_temp (Arrhenius R_i(T)) acts in the controller once the cells' temperature is known: the
    # same R_i the model gives, in both the numpy tables (eco) and the CasADi function (tracking, the NLP peer)
    model = Model("biro").with_effect("battery_resistance_temp", {})
    base = Conditions.for_model(model)
    v, a = np.array([8.0]), np.array([0.8])  # a hard pull: I²R matters
    warm = MpcPhysics(model, Conditions(base.crew_mass_kg, base.ambient_temp_k, base.air_density, 298.15))
    cold = MpcPhysics(model, Conditions(base.crew_mass_kg, base.ambient_temp_k, base.air_density, 258.15))
    unknown = MpcPhysics(model, base)
    p_warm, p_cold = warm.cell_power_np(v, a, 0.0, 0.8)[0], cold.cell_power_np(v, a, 0.0, 0.8)[0]
    assert p_cold > p_warm * 1.002
    assert float(cold.cell_power(8.0, 0.8, 0.0, 0.8)) == pytest.approx(p_cold, rel=1e-6)
    st = RideState(speed=8.0, accel=0.8, slope=0.0, heading=None, air_density=base.air_density, soc=0.8,
                   battery_temp_k=258.15)
    r_cold = model.internal_resistance(st)
    truth = model.battery().solve(model.point(st, base.crew_mass_kg).terminal_power, 0.8, r_cold).ideal_power_w
    assert p_cold == pytest.approx(float(truth), rel=1e-9)
    assert unknown.cell_power_np(v, a, 0.0, 0.8)[0] == pytest.approx(
        MpcPhysics(Model("biro"), Conditions.for_model(Model("biro"))).cell_power_np(v, a, 0.0, 0.8)[0], rel=1e-12)
