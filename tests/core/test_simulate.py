"""The virtual car against an independent implementation of the contract's physics, and the driver."""

import subprocess
import sys

import numpy as np
import pytest

from biro_core.cycles import load_cycle
from biro_core.model import Model
from biro_core.simulate import simulate
from biro_core.telemetry import read_telemetry


def biro(*args):
    return subprocess.run([sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True, text=True)


def independent_energy_j(csv_path, crew=80.0, aux_w=0.0):
    """Contract §2 written again from scratch, from the CSV's own speed and elevation only."""
    tel = read_telemetry(csv_path)
    t, v, z = tel.columns["t_s"], tel.columns["speed_mps"], tel.columns["elevation_m"]
    m, g, r = 369.0 + crew, 9.81, 0.2526
    dt = np.diff(t)
    a = np.diff(v) / dt  # forward differences: the step each sample starts
    ds = 0.5 * (v[1:] + v[:-1]) * dt
    dz = np.diff(z)
    sin_a = np.divide(dz, ds, out=np.zeros_like(dz), where=ds > 1e-6)
    sin_a = np.clip(sin_a, -0.3, 0.3)
    cos_a = np.sqrt(1 - sin_a**2)
    vk = v[:-1]
    f = 1.07 * m * a + m * g * 0.032 * cos_a + 0.5 * 1.2 * 0.46 * 1.3 * vk * vk + m * g * sin_a
    f = np.where(vk > 0.05, f, 0.0)
    soc = tel.columns["soc_pct"][:-1]
    f_motor = np.where(f > 0, f, np.where(soc < 85.0, np.maximum(f, -400.0), 0.0))
    p_mech = f_motor * vk
    loss = 10.0 * vk / r + 0.0311 * (f_motor * r) ** 2
    p = np.where(f_motor > 0, p_mech + loss, np.where(f_motor < 0, np.minimum(0.0, p_mech + loss), 0.0))
    p = np.where(vk > 0.05, p, 0.0) + aux_w
    return float(np.sum(p * dt)), float(t[-1] - t[0])


def reference_energy_j(csv_path, hidden=None, grade_sign: float = 1.0):
    """tests/reference_physics.py on the CSV's own speed and elevation (the contract written again).

    Acceleration: the centred difference of the logged speed (the virtual car steps at 0.1 s); slope:
    rise over run of the logged elevation over ±10 m of road (0.01 m steps in the CSV are too coarse
    for one 0.1 s step); SOC from the CSV's first sample, then by eq. 7 in the reference."""
    import reference_physics as rp

    tel = read_telemetry(csv_path)
    t, v, z = tel.columns["t_s"], tel.columns["speed_mps"], tel.columns["elevation_m"]
    a = np.gradient(v, t)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    du, first = np.unique(d, return_index=True)
    zu = z[first]
    slope_u = (np.interp(du + 10.0, du, zu) - np.interp(du - 10.0, du, zu)) / (
        np.minimum(du + 10.0, du[-1]) - np.maximum(du - 10.0, du[0]))
    slope = grade_sign * np.interp(d, du, slope_u)
    ride = rp.run(t, v, a, slope, soc0=tel.columns["soc_pct"][0] / 100.0, h=hidden)
    return ride.energy_j


def one_way_hilly_cycle(path):
    """A cycle CSV (contract §4: t_s, speed_mps, elevation_m) over a one-way hilly road: 2.2 km, 42 m
    net climb on rolling hills, three stops (the reference rides' profile, at 1 Hz)."""
    import reference_physics as rp

    t, v, _a, z, _s = rp.drive(300.0, dt=1.0)
    path.write_text("t_s,speed_mps,elevation_m\n" + "\n".join(f"{a:.1f},{b:.4f},{c:.3f}" for a, b, c in zip(t, v, z)))
    return path


def test_one_way_hilly_ride_energy_matches_independent_physics(tmp_path):
    """On a one-way route the grade's work m·g·Δh does not cancel, so its sign shows. Measured (-s prints
    it): the simulated ride and the reference differ by 0.011 %; a flipped grade moves the energy by
    −52 %, rolling × 1.05 by +2.2 %, aero × 1.05 by ≈ +0.4 % (5 % of ~60 kJ of drag work; bench/mutants.py
    aero_x1.05 fails here). The 0.2 % tolerance is 18× the agreement and half the smallest of these."""
    import reference_physics as rp

    out = tmp_path / "hilly.csv"
    res = biro("simulate", "--cycle", one_way_hilly_cycle(tmp_path / "cycle.csv"), "--noise", "none", "--csv", out)
    assert res.returncode == 0, res.stderr
    e_meas = measured_energy_j(out)
    e_ref = reference_energy_j(out)
    e_flip = reference_energy_j(out, grade_sign=-1.0)
    e_roll = reference_energy_j(out, rp.Hidden(c_r=1.05 * rp.C_R))
    z = read_telemetry(out).columns["elevation_m"]
    print(f"\none-way hilly ride: climb {z[-1] - z[0]:.1f} m; simulate {e_meas / 1e3:.2f} kJ, reference "
          f"{e_ref / 1e3:.2f} kJ ({100 * (e_meas / e_ref - 1):+.3f} %); flipped grade {e_flip / 1e3:.2f} kJ "
          f"({100 * (e_flip / e_ref - 1):+.1f} %), rolling x1.05 {e_roll / 1e3:.2f} kJ "
          f"({100 * (e_roll / e_ref - 1):+.2f} %)")
    assert z[-1] - z[0] > 30.0
    assert e_meas == pytest.approx(e_ref, rel=0.002)
    assert abs(e_flip / e_ref - 1) > 0.1 and abs(e_roll / e_ref - 1) > 0.01  # what the tolerance must catch


def measured_energy_j(csv_path):
    tel = read_telemetry(csv_path)
    p = tel.columns["battery_voltage_v"] * tel.columns["battery_current_a"]
    return float(np.trapezoid(p, tel.columns["t_s"]))


def test_paper_route_energy_matches_independent_physics(tmp_path):
    out = tmp_path / "r.csv"
    res = biro("simulate", "--cycle", "paper-route", "--noise", "none", "--csv", out)
    assert res.returncode == 0, res.stderr
    e_meas = measured_energy_j(out)
    e_ind, _ = independent_energy_j(out)
    assert e_meas == pytest.approx(e_ind, rel=0.02)
    tel = read_telemetry(out)
    dist = np.trapezoid(tel.columns["speed_mps"], tel.columns["t_s"])
    assert dist == pytest.approx(2440, rel=0.03)
    z = tel.columns["elevation_m"]
    assert np.sum(np.maximum(np.diff(z), 0)) == pytest.approx(19.0, rel=0.15)


def test_aux_load_adds_power_times_ride_time(tmp_path):
    base, aux = tmp_path / "a.csv", tmp_path / "b.csv"
    assert biro("simulate", "--cycle", "paper-route", "--noise", "none", "--csv", base).returncode == 0
    res = biro("simulate", "--cycle", "paper-route", "--noise", "none", "--effect", "aux_load:power_w=200",
               "--csv", aux)
    assert res.returncode == 0, res.stderr
    tel = read_telemetry(aux)
    duration = tel.columns["t_s"][-1] - tel.columns["t_s"][0]
    rise = measured_energy_j(aux) - measured_energy_j(base)
    assert rise == pytest.approx(200.0 * duration, rel=0.01)


def test_pid_follows_wltc1_where_the_car_can_keep_up():
    sim = simulate(Model(), load_cycle("wltc1"))
    track = sim.tracking()
    assert track["rmse_mps"] * 3.6 < 0.5
    spans = sim.cannot_keep_up_spans()
    over_top = sim.target_speed > 12.5
    assert over_top.any() and all(sim.saturated[over_top])  # WLTC class 1 exceeds 45 km/h: said, not hidden
    assert spans and track["share_cannot_keep_up"] > 0.05


@pytest.mark.parametrize("cycle", ["ece15", "paper-route"])
def test_same_gains_across_cycles_and_crews(cycle):
    for crew in (80.0, 160.0):
        sim = simulate(Model(), load_cycle(cycle), crew_mass_kg=crew)
        assert sim.tracking()["rmse_mps"] * 3.6 < 0.5


def test_simulated_trajectory_reproduces_driver_force():
    """Evaluating the simulated trajectory gives back exactly the wheel force the driver applied."""
    sim = simulate(Model(), load_cycle("ece15"))
    ev = sim.evaluation
    moving = sim.speed > 0.05
    a_back = np.diff(sim.speed) / np.diff(sim.t_s)
    assert np.allclose(a_back, sim.accel[:-1], atol=1e-9)
    assert np.all(np.isfinite(ev.battery_power)) and not ev.over_demand[moving].any()


def test_bad_options_exit_2_with_reason(tmp_path):
    res = biro("simulate", "--cycle", "paper-route", "--effect", "warp_drive", "--csv", tmp_path / "x.csv")
    assert res.returncode == 2 and "catalog" in res.stderr and "Traceback" not in res.stderr
    res = biro("simulate", "--cycle", "paper-route", "--effect", "aux_load:power_w=-5", "--csv", tmp_path / "x.csv")
    assert res.returncode == 2 and "power_w" in res.stderr
    res = biro("simulate", "--cycle", "paper-route", "--drop", "wind", "--csv", tmp_path / "x.csv")
    assert res.returncode == 2 and "not in the model" in res.stderr


def test_battery_temp_reaches_the_pack_effects_and_the_log(tmp_path):
    """`biro simulate --battery-temp C`: the pack temperature acts on the effects that read it and is logged as
    `battery_temp_c`, so a ride with a hidden cold-pack effect can be made and diagnosed. Truth written here:
    the recuperation cap k·(T − T_0) at the motor shaft bounds the charging power at the terminals, and
    R_i(T)/R_i(25 °C) = exp(B·(1/T − 1/298.15 K)) from (OCV − V)/I."""
    from biro_core.commands.simulate import simulated_ride
    from biro_core.profile import load_profile
    from biro_core.ride import prepare_ride

    cap = ["cold_regen_limit:w_per_kelvin=200,zero_temp_k=268.15"]  # 1 kW at 0 °C, 6 kW at 25 °C
    cold, _s, _m = simulated_ride("ece15", cap, noise=False, battery_temp_c=0.0)
    warm, _s, _m = simulated_ride("ece15", cap, noise=False, battery_temp_c=25.0)
    p_cold = cold.columns["battery_voltage_v"] * cold.columns["battery_current_a"]  # W, + = discharging
    p_warm = warm.columns["battery_voltage_v"] * warm.columns["battery_current_a"]
    assert p_warm.min() < -1200.0  # warm, the car recuperates more than the cold cap allows ...
    assert p_cold.min() >= -1000.0  # ... cold, never more than k·(T − T_0) = 1 kW at the shaft reaches the pack
    assert np.all(cold.columns["battery_temp_c"] == 0.0)
    prepared = prepare_ride(cold, load_profile("biro"))
    assert np.allclose(prepared.inputs.battery_temp_k, 273.15)

    b_k = 3000.0
    r_eff = {}
    for temp_c in (0.0, 25.0):
        tel, sim, car = simulated_ride("ece15", [f"battery_resistance_temp:activation_k={b_k:g}"], noise=False,
                                       battery_temp_c=temp_c)
        v, i = tel.columns["battery_voltage_v"], tel.columns["battery_current_a"]
        ocv = car.battery().ocv(sim.evaluation.soc)
        strong = np.abs(i) > 20.0
        r_eff[temp_c] = float(np.median((ocv - v)[strong] / i[strong]))
    assert r_eff[0.0] / r_eff[25.0] == pytest.approx(np.exp(b_k * (1 / 273.15 - 1 / 298.15)), rel=0.02)

    out = tmp_path / "cold.csv"
    res = biro("simulate", "--cycle", "ece15", "--battery-temp", "-5", "--noise", "none", "--csv", out)
    assert res.returncode == 0, res.stderr
    assert np.all(read_telemetry(out).columns["battery_temp_c"] == -5.0)
    bad = biro("simulate", "--cycle", "ece15", "--battery-temp", "95", "--csv", tmp_path / "x.csv")
    assert bad.returncode == 2 and "--battery-temp 95" in bad.stderr
