"""The physics core against independent truth: analytic sums, closed forms, conservation laws."""

import math

import numpy as np
import pytest

from biro_core.battery import Battery
from biro_core.effects import CATALOG, RideState
from biro_core.model import Model, RideInputs, lossless_model
from biro_core.numerics import integrate
from biro_core.ops import CASADI, NUMPY
from biro_core.profile import load_profile
from biro_core.simulate import coast_down

G = 9.81
BIRO = load_profile("biro")
MASS = 369.0 + 80.0


def ride(t, v, a, slope=None, **kw):
    return RideInputs(t_s=t, speed=v, accel=a, slope=np.zeros_like(t) if slope is None else slope, **kw)


@pytest.mark.parametrize("speed", [3.0, 8.33, 12.5])
def test_constant_speed_cruise_equals_analytic_resistances(speed):
    t = np.arange(0.0, 60.0, 0.1)
    v = np.full(t.size, speed)
    slope = 0.03
    ev = Model().evaluate(ride(t, v, np.zeros_like(v), np.full(t.size, slope)))
    alpha = math.atan(slope)
    f = MASS * G * 0.032 * math.cos(alpha) + 0.5 * 1.2 * 0.46 * 1.3 * speed**2 + MASS * G * math.sin(alpha)
    torque = f * 0.2526
    expected = f * speed + 10.0 * speed / 0.2526 + 0.0311 * torque**2
    assert ev.battery_power == pytest.approx(np.full(t.size, expected), rel=1e-12)
    assert ev.point.wheel_force == pytest.approx(np.full(t.size, f), rel=1e-12)


def test_coast_down_matches_closed_form_of_eq_10():
    """J·m·dv/dt = −(a·v² + b): v(t) = √(b/a)·tan(atan(v0·√(a/b)) − √(ab)·t/(J·m))."""
    model = Model(effects=["inertia", "rolling", "aero"])
    v0 = 12.0
    t, v = coast_down(model, v0, duration_s=40.0, dt=0.01)
    a = 0.5 * 1.2 * 0.46 * 1.3
    b = MASS * G * 0.032
    jm = 1.07 * MASS
    phase = math.atan(v0 * math.sqrt(a / b)) - math.sqrt(a * b) * t / jm
    exact = np.where(phase > 0, math.sqrt(b / a) * np.tan(np.maximum(phase, 0.0)), 0.0)
    moving = exact > 0.2
    assert np.max(np.abs(v[moving] - exact[moving])) < 1e-6
    vs = model.standstill  # below it the brakes hold the car
    t_stop_exact = (math.atan(v0 * math.sqrt(a / b)) - math.atan(vs * math.sqrt(a / b))) * jm / math.sqrt(a * b)
    t_stop = t[np.argmax(v <= vs)]
    assert t_stop == pytest.approx(t_stop_exact, abs=0.02)


def test_lossless_model_conserves_energy():
    """Net wheel work = Δ kinetic (with J) + Δ potential + dissipated (rolling + aero)."""
    t = np.linspace(0.0, 120.0, 120_001)
    v = 6.0 + 4.0 * np.sin(2 * np.pi * t / 60.0) ** 2
    a = 4.0 * 2 * np.sin(2 * np.pi * t / 60.0) * np.cos(2 * np.pi * t / 60.0) * 2 * np.pi / 60.0
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    height = 5.0 * np.sin(x / 80.0)  # rolling hills; slope = dh/dx along the road
    slope = np.tan(np.arcsin(np.clip(5.0 / 80.0 * np.cos(x / 80.0), -1, 1)))
    model = lossless_model(max_recuperation=False)
    ev = model.evaluate(ride(t, v, a, slope))
    net_wheel_work = integrate(ev.point.wheel_force * v, t)
    d_kinetic = 0.5 * 1.07 * MASS * (v[-1] ** 2 - v[0] ** 2)
    d_potential = MASS * G * (height[-1] - height[0])
    e = ev.energy_by_effect()
    dissipated = e["rolling"] + e["aero"]
    assert net_wheel_work == pytest.approx(d_kinetic + d_potential + dissipated, rel=1e-6)
    # and with no recuperation the braking part is dissipated by the friction brakes
    assert e["friction_brake"] > 0
    # the parts close on the energy drawn from the cells
    assert sum(e.values()) == pytest.approx(integrate(ev.ideal_power, t), rel=1e-9)
    assert integrate(ev.battery_power, t) == pytest.approx(integrate(np.maximum(ev.point.wheel_force, 0) * v, t))


def test_soc_drop_equals_ideal_energy_over_capacity():
    t = np.arange(0.0, 600.0, 0.1)
    v = np.full(t.size, 10.0)
    ev = Model().evaluate(ride(t, v, np.zeros_like(v), soc0=0.7))
    e_ideal = integrate(ev.ideal_power, t)
    assert 0.7 - ev.soc[-1] == pytest.approx(e_ideal / BIRO.energy_j, rel=1e-9)
    assert BIRO.energy_j == pytest.approx(44.4 * 111 * 3600)
    # ideal power exceeds terminal power by exactly I²R
    assert ev.ideal_power - ev.battery_power == pytest.approx(ev.current**2 * 0.019, rel=1e-9)


@pytest.mark.parametrize("power", [-4000.0, -500.0, 0.0, 800.0, 5000.0])
@pytest.mark.parametrize("soc", [0.1, 0.5, 0.84])
def test_battery_current_solves_eq_6_both_signs(power, soc):
    bat = Battery(BIRO, r_i_ohm=0.019)
    res = bat.solve(np.array([power]), soc)
    i, v_oc = res.current_a[0], res.ocv_v
    assert v_oc * i - i * i * 0.019 == pytest.approx(power, abs=1e-9)
    assert math.copysign(1, i) == math.copysign(1, power) or power == 0
    assert res.voltage_v[0] == pytest.approx(v_oc - i * 0.019)
    assert res.over_demand[0] == (i < -60.0 or i > 150.0)  # the pack limits of the profile


@pytest.mark.parametrize("power", [-4000.0, 0.0, 5000.0])
@pytest.mark.parametrize("soc", [0.1, 0.84])
def test_battery_current_in_casadi_solves_eq_6_as_numpy_does(power, soc):
    """The MPC's current (CasADi) is the battery's eq. 6, and satisfies P = V_oc·I − I²R by itself."""
    bat = Battery(BIRO, r_i_ohm=0.019)
    i_casadi = float(bat.current_casadi(power, soc))
    assert i_casadi == pytest.approx(float(bat.solve(np.array([power]), soc).current_a[0]), rel=1e-12, abs=1e-12)
    assert float(bat.ocv(soc)) * i_casadi - i_casadi**2 * 0.019 == pytest.approx(power, abs=1e-9)


def test_battery_over_demand_is_flagged_not_hidden():
    bat = Battery(BIRO, r_i_ohm=0.019)
    v_oc = bat.ocv(0.5)
    p_max = v_oc**2 / (4 * 0.019)
    res = bat.solve(np.array([0.5 * p_max, 1.5 * p_max, 5000.0, -5000.0]), 0.5)
    assert list(res.over_demand) == [True, True, False, True]  # > 150 A, impossible, ok, > 60 A charge
    assert res.current_a[1] == pytest.approx(v_oc / (2 * 0.019))


def test_ocv_follows_the_contract_table():
    bat = Battery(BIRO)
    assert bat.ocv(0.0) == pytest.approx(36.0)
    assert bat.ocv(1.0) == pytest.approx(50.4)
    assert bat.ocv(0.55) == pytest.approx(12 * (3.79 + 3.85) / 2)


def test_regen_only_below_85_percent_soc():
    t = np.arange(0.0, 10.0, 0.1)
    v = np.full(t.size, 10.0)
    a = np.full(t.size, -2.0)  # wheel force 1.07·449·(-2) + 177 N ≈ -784 N: regen takes 400 N, friction the rest
    high = Model().evaluate(ride(t, v, a, soc0=0.9))
    low = Model().evaluate(ride(t, v, a, soc0=0.6))
    assert np.all(high.point.drive_power == 0)  # no recuperation at SOC ≥ 85 %
    assert np.all(low.point.motor_force == pytest.approx(-400.0))
    assert np.all(low.point.drive_power < 0)
    # recuperated electrical power is the mechanical power less the losses
    p_mech = -400.0 * 10.0
    loss = 10.0 * 10.0 / 0.2526 + 0.0311 * (400 * 0.2526) ** 2
    assert low.point.drive_power[0] == pytest.approx(p_mech + loss)


def test_standstill_draws_only_aux():
    t = np.arange(0.0, 10.0, 0.1)
    v = np.zeros(t.size)
    ev = Model().with_effect("aux_load", {"power_w": 150.0}).evaluate(ride(t, v, np.full(t.size, 0.5)))
    assert ev.battery_power == pytest.approx(np.full(t.size, 150.0))


def _random_states(n, seed=3):
    rng = np.random.default_rng(seed)
    return dict(
        speed=rng.uniform(0.0, 14.0, n), accel=rng.uniform(-3, 2, n), slope=rng.uniform(-0.12, 0.12, n),
        heading=rng.uniform(0, 2 * np.pi, n), ambient_temp_k=rng.uniform(250, 310, n),
        air_density=rng.uniform(1.1, 1.35, n), soc=rng.uniform(0.5, 0.95, n),
        battery_temp_k=rng.uniform(250, 310, n),
    )


@pytest.mark.parametrize("effect", sorted(set(CATALOG) - {"inertia"}))
def test_numpy_and_casadi_agree_for_every_effect(effect):
    import casadi as ca

    base = ["inertia"] if effect in ("battery_resistance",) else ["inertia", "rolling", "aero"]
    if effect in ("road_load",):
        base = ["inertia"]
    names = base + [effect] + (["regen"] if effect in ("motor_losses", "drive_efficiency", "cold_regen_limit") else [])
    names += ["battery_resistance"] if effect == "battery_resistance_temp" else []
    model = Model(effects=list(dict.fromkeys(names)))
    if effect == "cold_regen_limit":  # a cap that binds on some of the random states
        model.values["regen"]["max_force_n"] = 4000.0
        model.values[effect].update(w_per_kelvin=500.0, zero_temp_k=255.0)
    states = _random_states(200)
    pt_np = model.point(RideState(**states), 80.0, NUMPY)
    sym = {k: ca.SX.sym(k) for k in states}
    pt_ca = model.point(RideState(**sym), 80.0, CASADI)
    outputs = ["wheel_force", "motor_force", "friction_force", "drive_power", "terminal_power"]
    f = ca.Function("f", list(sym.values()), [ca.SX(getattr(pt_ca, o)) for o in outputs]
                    + [ca.SX(v) for v in pt_ca.forces.values()])
    fmap = f.map(200)
    res = fmap(*[states[k][None, :] for k in sym])
    expected = [np.broadcast_to(getattr(pt_np, o), (200,)) for o in outputs] + list(pt_np.forces.values())
    for got, want in zip(res, expected):
        assert np.max(np.abs(np.asarray(got).ravel() - want)) < 1e-9
    r_np = np.broadcast_to(np.asarray(model.internal_resistance(RideState(**states), NUMPY), dtype=float), (200,))
    r_ca = ca.Function("r", list(sym.values()), [ca.SX(model.internal_resistance(RideState(**sym), CASADI))]).map(200)
    assert np.max(np.abs(np.asarray(r_ca(*[states[k][None, :] for k in sym])).ravel() - r_np)) < 1e-12
    if effect == "battery_resistance_temp":
        assert np.ptp(r_np) > 0.5 * model.battery().r_i_ohm  # it acts on the random cell temperatures
    # the battery model is symbolic too
    bat = model.battery()
    assert float(bat.ocv_casadi(0.37)) == pytest.approx(float(bat.ocv(0.37)), abs=1e-12)


def test_every_effect_has_documented_bounded_parameters():
    for name, cls in CATALOG.items():
        assert cls.summary, name
        for p in cls.params:
            assert p.lower <= p.default <= p.upper, (name, p.name)
            assert p.unit and p.doc


# --- the Model against the contract written again (tests/reference_physics.py) ------------------------


@pytest.mark.parametrize(
    ("effects", "hidden", "kw"),
    [
        ({}, {}, {}),
        ({"aux_load": {"power_w": 150.0}}, {"aux_w": 150.0}, {}),
        ({"extra_mass": {"mass_kg": 90.0}}, {"extra_kg": 90.0}, {}),
        ({"wind": {"speed_mps": 4.0, "from_deg": 60.0}}, {"wind_mps": 4.0, "wind_from_deg": 60.0}, {"heading": True}),
        ({"wind": {"speed_mps": 3.0}}, {"wind_mps": 3.0}, {}),
        ({"cold_road_load": {"per_kelvin": 0.01}}, {"cold_per_k": 0.01, "ambient_c": 2.0}, {"temp_c": 2.0}),
        ({}, {}, {"soc0": 0.95, "crew": 160.0}),  # SOC ≥ 85 % throughout: no regen; a heavier crew
    ],
    ids=["default", "aux_load", "extra_mass", "wind", "headwind", "cold_road_load", "full-battery"],
)
def test_model_equals_the_reference_physics_on_a_hilly_ride(effects, hidden, kw):
    """`Model.evaluate` on an analytic hilly ride (stops, friction braking beyond 400 N of regen, 42 m
    climb) gives the reference car's wheel force and terminal power to 1e-9, current and voltage to
    1e-5 relative (the Model settles SOC and V_oc in two passes, the reference per sample)."""
    import reference_physics as rp

    t, v, a, _z, s = rp.drive(300.0)
    psi = rp.loop_heading(t, v) if kw.get("heading") else None
    soc0, crew = kw.get("soc0", 0.8), kw.get("crew", 80.0)
    ref = rp.run(t, v, a, s, crew_kg=crew, soc0=soc0, h=rp.Hidden(**hidden), heading=psi)
    model = Model()
    for name, values in effects.items():
        model = model.with_effect(name, values)
    temp = None if "temp_c" not in kw else np.full(t.size, kw["temp_c"] + 273.15)
    ev = model.evaluate(ride(t, v, a, s, soc0=soc0, crew_mass_kg=crew, heading=psi, ambient_temp_k=temp))
    scale = np.max(np.abs(ref.terminal_w))
    assert np.max(np.abs(ev.point.wheel_force - ref.wheel_force)) < 1e-9 * np.max(np.abs(ref.wheel_force))
    assert np.max(np.abs(ev.battery_power - ref.terminal_w)) < 1e-9 * scale
    assert np.max(np.abs(ev.current - ref.current_a)) < 1e-5 * np.max(np.abs(ref.current_a))
    assert np.max(np.abs(ev.voltage - ref.voltage_v)) < 1e-5 * 50.0
    assert np.max(np.abs(ev.soc - ref.soc)) < 1e-7
    assert ev.battery_energy_j == pytest.approx(ref.energy_j, rel=1e-9)
    braking = ref.wheel_force < -400.0
    assert braking.any() and (ref.soc[braking] < 0.85).all() == (soc0 < 0.85)  # the ride exercises what it says
