"""The cell-temperature effects (battery_resistance_temp, cold_regen_limit) against rides written here.

Truth is independent of the catalog: the voltage steps are written from R(T) = R_25·exp(B·(1/T − 1/298.15 K))
and the battery power from the force balance with a recuperation cap k·max(0, T − T_0), both in numpy below;
the fits see only the logged columns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from biro_core.effects import RideState, parse_effect_spec
from biro_core.errors import BiroInputError
from biro_core.fit import fit_profile, fit_resistance_temp, voltage_steps
from biro_core.model import Model
from biro_core.ops import CASADI, NUMPY, SCALAR
from biro_core.profile import load_profile, profile_from_dict
from biro_core.residuals import terminal_power
from biro_core.ride import prepare_ride
from biro_core.telemetry import telemetry_from_columns

PROFILE = load_profile("bmw_i3")
ZERO_C = 273.15


def step_ride(r25: float, b_k: float, seed: int = 1, noise_v: float = 0.05):
    """Constant speed, the current stepping 20 ↔ 120 A every 2 s, the pack warming from −5 to 35 °C."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1200.0, 0.1)
    amp = np.where((t // 2.0) % 2 == 0, 20.0, 120.0)
    temp_c = -5.0 + 40.0 * t / t[-1]
    r = r25 * np.exp(b_k * (1.0 / (temp_c + ZERO_C) - 1.0 / 298.15))
    volt = 360.0 - amp * r + rng.normal(0.0, noise_v, t.size)
    cols = {"t_s": t, "speed_mps": np.full(t.size, 10.0), "battery_voltage_v": volt, "battery_current_a": amp,
            "battery_temp_c": temp_c}
    return prepare_ride(telemetry_from_columns(cols, {"vehicle": "bmw_i3"}), PROFILE)


def test_arrhenius_resistance_is_recovered_from_voltage_steps() -> None:
    truth_r, truth_b = 0.065, 3400.0
    ride = step_ride(truth_r, truth_b)
    fit = fit_resistance_temp(Model(PROFILE), [voltage_steps(ride)])
    assert abs(fit.activation_k - truth_b) < max(3 * fit.sigma_activation_k, 0.0) + 0.03 * truth_b
    assert abs(fit.activation_k - truth_b) < 0.03 * truth_b
    assert abs(fit.r_ref_ohm - truth_r) < 0.02 * truth_r
    assert fit.delta_bic < -10  # the data support R(T) over a constant
    # a pack whose resistance does not depend on temperature: B near 0 and no support for it
    flat = fit_resistance_temp(Model(PROFILE), [voltage_steps(step_ride(0.08, 0.0, seed=2))])
    assert flat.activation_k < 150.0 and flat.delta_bic > -10


CAP_TRUTH = {"w_per_kelvin": 1500.0, "zero_temp_k": 268.15}
BASE = {
    "inertia": {"rotating_mass_factor": 1.07},
    "rolling": {"c_r": 0.011},
    "aero": {"c_a": 0.29, "frontal_area_m2": 2.38},
    "drive_efficiency": {"eta_drive": 0.9, "eta_regen": 0.8, "idle_power_w": 400.0},
    "regen": {"max_force_n": 3500.0, "soc_limit": 1.0},
}


def brake_ride(seed: int = 3, noise_w: float = 200.0, cap_truth: dict[str, float] = CAP_TRUTH):
    """Cycles of cosine speed-ups to 20 m/s and braking to rest, the pack warming from 0 to 25 °C; the power is
    written here from the physics (numpy), not by the catalog."""
    rng = np.random.default_rng(seed)
    dt, pieces = 0.1, []
    for _ in range(30):
        for v0, v1, dur in ((0.0, 20.0, 14.0), (20.0, 20.0, 8.0), (20.0, 0.0, 11.0), (0.0, 0.0, 4.0)):
            tau = np.arange(0.0, dur, dt) / dur
            pieces.append(v0 + (v1 - v0) * 0.5 * (1 - np.cos(np.pi * tau)))
    speed = np.concatenate(pieces)
    t = np.arange(speed.size) * dt
    temp_c = 25.0 * t / t[-1]
    cols = {"t_s": t, "speed_mps": speed, "battery_voltage_v": np.full(t.size, 360.0),
            "battery_current_a": np.ones(t.size), "battery_temp_c": temp_c}
    ride = prepare_ride(telemetry_from_columns(cols, {"vehicle": "bmw_i3", "crew_mass_kg": "80"}), PROFILE)
    v, a = ride.inputs.speed, ride.inputs.accel
    mass = PROFILE.vehicle["mass_kg"] + 80.0
    force = 1.07 * mass * a + mass * 9.81 * 0.011 + 0.5 * 1.2 * 0.29 * 2.38 * v * v
    cap = cap_truth["w_per_kelvin"] * np.maximum(0.0, temp_c + ZERO_C - cap_truth["zero_temp_k"])
    limit = np.minimum(3500.0, cap / np.maximum(v, 0.5))
    motor = np.where(force > 0, force, np.maximum(force, -limit))
    p_mech = motor * v
    drive = np.where(motor > 0, p_mech / 0.9, p_mech * 0.8)
    power = np.where(v > PROFILE.vehicle["standstill_speed_mps"], drive, 0.0) + 400.0
    return dataclasses.replace(ride, measured_power=power + rng.normal(0.0, noise_w, t.size))


def test_cold_regen_limit_is_recovered_from_battery_power() -> None:
    ride = brake_ride()
    names = list(BASE) + ["cold_regen_limit"]
    # the start must bind somewhere: a cap above every braking power has no gradient (the effect's default does)
    start = Model(PROFILE, names, {**BASE, "cold_regen_limit": {"w_per_kelvin": 2500.0, "zero_temp_k": 258.0}})
    fit = fit_profile(start, [("syn", ride)], [("cold_regen_limit", "w_per_kelvin"),
                                                 ("cold_regen_limit", "zero_temp_k")])
    got = fit.values["cold_regen_limit"]
    assert abs(got["w_per_kelvin"] - CAP_TRUTH["w_per_kelvin"]) < 0.03 * CAP_TRUTH["w_per_kelvin"]
    assert abs(got["zero_temp_k"] - CAP_TRUTH["zero_temp_k"]) < 1.0
    # without the cap the same model cannot reach the power: the residual is larger than the noise
    plain = Model(PROFILE, list(BASE), BASE)
    rms_plain = float(np.sqrt(np.mean((ride.measured_power - terminal_power(plain, ride.inputs)) ** 2)))
    rms_fit = float(np.sqrt(np.mean((ride.measured_power - terminal_power(fit.model, ride.inputs)) ** 2)))
    assert rms_fit < 1.1 * 200.0 < rms_plain


def _without_temp(ride):
    tel = ride.telemetry
    cols = {k: v for k, v in tel.columns.items() if k != "battery_temp_c"}
    return prepare_ride(telemetry_from_columns(cols, dict(tel.meta)), PROFILE)


def test_absent_battery_temperature_leaves_every_result_unchanged() -> None:
    ride = brake_ride(noise_w=0.0)
    bare = _without_temp(ride)
    assert bare.inputs.battery_temp_k is None and "battery_temp" not in bare.available
    assert "battery_temp" in ride.available
    old = Model(PROFILE)
    old = old.without("battery_resistance_temp") if old.has("battery_resistance_temp") else old  # as before it
    new = old.with_effect("battery_resistance_temp").with_effect("cold_regen_limit")
    e_old, e_new = old.evaluate(bare.inputs), new.evaluate(bare.inputs)
    for field in ("battery_power", "current", "voltage", "soc", "battery_loss", "ideal_power"):
        np.testing.assert_array_equal(getattr(e_old, field), getattr(e_new, field))
    np.testing.assert_array_equal(terminal_power(old, bare.inputs), terminal_power(new, bare.inputs))
    # and a ride that logs the temperature, with a model that has neither effect, is the ride without it
    e_col = old.evaluate(ride.inputs)
    for field in ("battery_power", "voltage", "soc"):
        np.testing.assert_array_equal(getattr(e_old, field), getattr(e_col, field))
    # with the effects and the temperature logged they act: a cold pack sags more and recuperates less
    e_act = new.evaluate(ride.inputs)
    assert float(np.sum(e_act.battery_loss)) > float(np.sum(e_old.battery_loss))
    assert float(np.sum(e_act.battery_power)) > float(np.sum(e_old.battery_power))


@pytest.mark.parametrize("spec", [
    "battery_resistance_temp:activation_k=-100", "battery_resistance_temp:activation_k=1e6",
    "battery_resistance_temp:ref_temp_k=25", "cold_regen_limit:zero_temp_k=-5", "cold_regen_limit:w_per_kelvin=0",
    "cold_regen_limit:w_per_kelvin=nan",
])
def test_bounds_refuse_nonsense(spec: str) -> None:
    with pytest.raises(BiroInputError):
        parse_effect_spec(spec)


def test_a_profile_with_nonsense_values_is_refused_and_sensor_garbage_is_missing() -> None:
    data = PROFILE.to_dict()
    data["effects"]["battery_resistance_temp"] = {"activation_k": -3000.0}
    with pytest.raises(BiroInputError, match="activation_k"):
        profile_from_dict(data)
    t = np.arange(0.0, 100.0, 0.1)
    cols = {"t_s": t, "speed_mps": np.full(t.size, 10.0), "battery_voltage_v": np.full(t.size, 360.0),
            "battery_current_a": np.full(t.size, 20.0), "battery_temp_c": np.full(t.size, 3276.7)}
    ride = prepare_ride(telemetry_from_columns(cols, {"vehicle": "bmw_i3"}), PROFILE)
    assert ride.inputs.battery_temp_k is None and "battery_temp" not in ride.available
    with pytest.raises(BiroInputError, match="battery_temp_c"):
        voltage_steps(ride)


def test_the_same_effects_on_numpy_floats_and_casadi() -> None:
    import casadi as ca

    model = Model(PROFILE).with_effect("battery_resistance_temp", {"activation_k": 3000.0}).with_effect(
        "cold_regen_limit", CAP_TRUTH)
    v, a, tk = ca.SX.sym("v"), ca.SX.sym("a"), ca.SX.sym("T")
    st = RideState(speed=v, accel=a, slope=0.0, soc=0.5, battery_temp_k=tk)
    pt = model.point(st, 80.0, CASADI)
    f = ca.Function("f", [v, a, tk], [pt.terminal_power, model.internal_resistance(st, CASADI)])
    r0 = model.battery().r_i_ohm
    for speed, acc, temp in ((15.0, -2.0, 275.0), (8.0, -1.0, 290.0), (20.0, 0.5, 260.0)):
        s_np = RideState(speed=np.array([speed]), accel=np.array([acc]), slope=np.zeros(1), soc=np.array([0.5]),
                         battery_temp_k=np.array([temp]))
        s_sc = RideState(speed=speed, accel=acc, slope=0.0, soc=0.5, battery_temp_k=temp)
        p_ca, r_ca = (float(x) for x in f(speed, acc, temp))
        assert p_ca == pytest.approx(float(model.point(s_np, 80.0, NUMPY).terminal_power[0]), rel=1e-9)
        assert p_ca == pytest.approx(model.point(s_sc, 80.0, SCALAR).terminal_power, rel=1e-9)
        assert r_ca == pytest.approx(r0 * np.exp(3000.0 * (1 / temp - 1 / 298.15)), rel=1e-9)
        assert model.internal_resistance(s_sc, SCALAR) == pytest.approx(r_ca, rel=1e-9)


def test_diagnosis_names_the_cold_regen_limit_on_a_cold_ride() -> None:
    """`biro diagnose` from the catalog's default start: the capped ride names cold_regen_limit first and gets
    its values back; the same ride without the cap (its power written without it) names nothing."""
    from biro_core.diagnose import diagnose

    plain = Model(PROFILE, list(BASE), BASE)
    capped = diagnose(brake_ride(), plain)
    sig = [c for c in capped.candidates if c.significant]
    assert sig and sig[0].effect == "cold_regen_limit", [(c.effect, c.reason) for c in capped.candidates]
    assert abs(sig[0].params["w_per_kelvin"] - CAP_TRUTH["w_per_kelvin"]) < 0.05 * CAP_TRUTH["w_per_kelvin"]
    assert abs(sig[0].params["zero_temp_k"] - CAP_TRUTH["zero_temp_k"]) < 1.5
    free = diagnose(brake_ride(cap_truth={"w_per_kelvin": 1e9, "zero_temp_k": 268.15}), plain)  # no braking reaches it
    assert not any(c.significant for c in free.candidates if c.effect == "cold_regen_limit")
