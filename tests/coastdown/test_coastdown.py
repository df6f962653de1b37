"""`biro coastdown` (contract §9) against coast-downs written from the physics in `synth.py`.

Truth is independent of the fit: an RK4 at 1 ms of the force balance in the test's own code, with
the Biro's numbers stated there; the fit never sees the true parameters, only noisy speeds."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from biro_core import coastdown as cd
from biro_core.cli import main
from biro_core.effects import RideState
from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.ops import NUMPY
from biro_core.profile import load_profile
from biro_core.telemetry import write_telemetry

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synth  # noqa: E402

PROFILE = load_profile("biro")
VEH = cd.vehicle_of(PROFILE)
NOISE = 0.05  # m/s, white
C_A, C_R = 0.46, 0.032


def _run(t, v, name="run", heading=None, slope=None):
    h = None if heading is None else np.full(t.size, math.radians(heading))
    return cd.CoastRun(name=name, t_s=t, speed_mps=v, mass_kg=synth.MASS, air_density=synth.RHO, slope=slope,
                       heading_rad=h)


def test_force_is_the_catalogs():
    """road_force_n is rolling + aero + grade + wind of the catalog, as Model.mechanics computes them."""
    model = Model(PROFILE, ["inertia", "rolling", "aero", "grade", "wind"],
                  {"wind": {"speed_mps": 2.0, "from_deg": 30.0}, "aero": {"c_a": 0.41}, "rolling": {"c_r": 0.027}})
    v = np.array([1.0, 5.0, 12.0])
    slope = np.array([0.03, -0.02, 0.0])
    heading = np.radians([0.0, 90.0, 200.0])
    st = RideState(speed=v, accel=np.zeros(3), slope=slope, heading=heading, air_density=1.25)
    _m, _air, _mov, _forces, wheel = model.mechanics(st, 80.0, NUMPY)
    ours = cd.road_force_n(VEH, 0.41, 0.027, 449.0, 1.25, v, slope, 2.0 * np.cos(math.radians(30.0) - heading))
    np.testing.assert_allclose(ours, wheel, rtol=1e-12)


def test_monte_carlo_coverage():
    """σ is honest: |error| ≤ 3σ in ≥ 95 % and ≤ 1σ in 60–76 % of 200 seeds, for C_a and C_r."""
    truth = [synth.truth_run(12.5, 15 / 3.6, 0.1, heading_deg=hd, wind_mps=0.8, wind_from_deg=20.0) for hd in (0, 180)]
    rng = np.random.default_rng(2026)
    within1 = np.zeros(2)
    within3 = np.zeros(2)
    seeds = 200
    for _ in range(seeds):
        runs = [_run(t, v + rng.normal(0, NOISE, t.size), heading=hd) for (t, v, _x), hd in zip(truth, (0, 180))]
        fit = cd.fit_runs(VEH, runs)
        z = np.abs([(fit.c_a - C_A) / fit.sigma_c_a, (fit.c_r - C_R) / fit.sigma_c_r])
        within1 += z <= 1.0
        within3 += z <= 3.0
    assert np.all(within3 / seeds >= 0.95), within3
    assert np.all((within1 / seeds >= 0.60) & (within1 / seeds <= 0.76)), within1 / seeds


def test_single_short_run_is_not_confident():
    """The paper's run (127 m, 28 → 14 km/h, 2 m down, 200 ms) cannot tell C_a from C_r: σ(C_a) is large."""
    t, v, x = synth.truth_run(28 / 3.6, 14 / 3.6, 0.2, slope_of_x=lambda x: -2.0 / 127.0)
    assert 100 < x[-1] < 160  # the paper's 127 m
    rng = np.random.default_rng(7)
    fit = cd.fit_runs(VEH, [_run(t, v + rng.normal(0, NOISE, t.size), slope=np.full(t.size, -2 / 127))])
    assert fit.sigma_c_a > 0.05
    assert fit.corr < -0.9
    assert abs(fit.c_a - C_A) < 3 * fit.sigma_c_a
    plan = cd.advise(VEH, fit)
    assert plan.pairs >= 1 and "more runs" in plan.text


def _write(tmp_path, name, tel):
    path = tmp_path / name
    write_telemetry(path, tel)
    return str(path)


def test_wind_cancels_with_runs_both_ways(tmp_path, capsys):
    """±1.5 m/s of wind biases one run's C_a; the pair each way, through the CLI and headings, recovers it."""
    rng = np.random.default_rng(11)
    paths = []
    for hd in (0.0, 180.0):
        t, v, _x = synth.truth_run(12.5, 10 / 3.6, 0.05, heading_deg=hd, wind_mps=1.5, wind_from_deg=0.0)
        paths.append(_write(tmp_path, f"run{int(hd)}.csv", synth.telemetry(t, v + rng.normal(0, NOISE, t.size),
                                                                           heading_deg=hd)))
    assert main(["coastdown", paths[0], "--json", str(tmp_path / "one.json")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())
    assert abs(one["c_a"] - C_A) > 3 * one["sigma_c_a"]  # a headwind run alone is wrong, and confidently so
    assert main(["coastdown", *paths, "--json", str(tmp_path / "two.json")]) == 0
    two = json.loads((tmp_path / "two.json").read_text())
    assert abs(two["c_a"] - C_A) < 2 * two["sigma_c_a"]
    assert abs(two["wind_mps"] - 1.5) < 3 * two["sigma_wind_mps"]
    assert "steady wind" in capsys.readouterr().out


def test_varying_grade_goes_through_the_integrator(tmp_path):
    """A run over a hill (elevation_m logged) is fitted by RK4 on the slope; C_a, C_r within 3σ."""
    def slope(x):
        return 0.02 * math.sin(2 * math.pi * x / 150.0)

    t, v, x = synth.truth_run(12.5, 5 / 3.6, 0.1, slope_of_x=slope)
    elev = np.array([0.02 * 150 / (2 * math.pi) * (1 - math.cos(2 * math.pi * xi / 150.0)) for xi in x])
    rng = np.random.default_rng(5)
    path = _write(tmp_path, "hill.csv", synth.telemetry(t, v + rng.normal(0, NOISE, t.size), elevation=elev))
    out = tmp_path / "hill.json"
    assert main(["coastdown", path, "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["run_details"][0]["integrator"] == "rk4"
    assert abs(data["c_a"] - C_A) < 3 * data["sigma_c_a"]
    assert abs(data["c_r"] - C_R) < 3 * data["sigma_c_r"]
    assert data["rmse_speed_mps"] == pytest.approx(NOISE, rel=0.1)
    # the same speeds taken as flat do not fit eq. 10: the grade is really used, and the misfit is said
    flat = cd.fit_runs(VEH, [_run(t, v + rng.normal(0, NOISE, t.size))])
    assert flat.rmse_speed_mps > 2 * NOISE
    assert any("correlated" in n for n in flat.notes)


def test_traction_at_the_start_is_trimmed(tmp_path, capsys):
    t, v, _x = synth.truth_run(12.5, 5 / 3.6, 0.05)
    current = np.where(t < 1.0, 40.0, 1.5)
    tel = synth.telemetry(t, v, current=current, source="pedal.csv")
    run = cd.run_from_ride(tel, PROFILE, "pedal.csv", VEH)
    assert "traction" in run.note and "trimmed" in run.note
    assert run.t_s[-1] == pytest.approx(t[-1] - 1.0, abs=0.2)
    assert main(["coastdown", _write(tmp_path, "pedal.csv", tel)]) == 0
    assert "trimmed to 1.0" in capsys.readouterr().err


def test_traction_in_the_middle_is_refused(tmp_path, capsys):
    t, v, _x = synth.truth_run(12.5, 5 / 3.6, 0.05)
    current = np.where((t > 8.0) & (t < 20.0), 30.0, 1.5)
    tel = synth.telemetry(t, v, current=current, source="driven.csv")
    with pytest.raises(BiroInputError, match="traction"):
        cd.run_from_ride(tel, PROFILE, "driven.csv", VEH)
    path = _write(tmp_path, "driven.csv", tel)
    assert main(["coastdown", path]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "above its standstill draw" in err


@pytest.mark.parametrize("seed", range(5))
def test_the_advice_when_driven_reaches_the_target(seed):
    """Drive the advised runs in simulation (the test's own physics, a steady wind), fit: ±0.02 reached."""
    rng = np.random.default_rng(seed)
    t, v, _x = synth.truth_run(28 / 3.6, 14 / 3.6, 0.2)
    first = _run(t, v + rng.normal(0, NOISE, t.size), name="first", heading=0.0)
    fit = cd.fit_runs(VEH, [first])
    assert cd.Z95_1D * fit.sigma_c_a > 0.02
    plan = cd.advise(VEH, fit)
    assert plan.pairs >= 1
    runs = [first]
    for k in range(plan.pairs):
        for hd in (0.0, 180.0):
            tt, vv, _ = synth.truth_run(plan.v_hi_mps, plan.v_lo_mps, plan.dt_s, heading_deg=hd, wind_mps=1.0,
                                        wind_from_deg=40.0)
            runs.append(_run(tt, vv + rng.normal(0, NOISE, tt.size), name=f"plan{k}{hd:.0f}", heading=hd))
    after = cd.fit_runs(VEH, runs)
    assert cd.Z95_1D * after.sigma_c_a <= 0.02
    assert abs(after.c_a - C_A) < 3 * after.sigma_c_a


def test_json_has_every_contract_field_and_the_plot_is_drawn(tmp_path):
    rng = np.random.default_rng(1)
    t, v, _x = synth.truth_run(12.5, 10 / 3.6, 0.1)
    path = _write(tmp_path, "r.csv", synth.telemetry(t, v + rng.normal(0, NOISE, t.size)))
    out, png = tmp_path / "o.json", tmp_path / "o.png"
    assert main(["coastdown", path, "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    for key, kind in (("c_a", float), ("c_r", float), ("sigma_c_a", float), ("sigma_c_r", float), ("corr", float),
                      ("runs", int), ("rmse_speed_mps", float), ("fit_ms", float), ("advice", str)):
        assert isinstance(data[key], kind), key
    assert data["runs"] == 1 and -1 <= data["corr"] <= 1
    assert data["rmse_speed_mps"] == pytest.approx(NOISE, rel=0.1)
    assert "C_a is known to" in data["advice"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_profile_without_frontal_area_is_refused(tmp_path):
    import yaml

    data = load_profile("bmw_i3").to_dict()
    del data["effects"]["aero"]  # the bmw_i3 profile states A (2.38 m²); without it C_a has no meaning
    path = tmp_path / "no_area.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
    with pytest.raises(BiroInputError, match="frontal_area_m2"):
        cd.vehicle_of(load_profile(str(path)))
    assert cd.vehicle_of(load_profile("bmw_i3")).frontal_area_m2 == 2.38


def _ordinary_ride(rng, dt=0.1):
    """Stand, drive up to speed (traction), coast (standstill draw), brake (recuperation), stand; twice."""
    ts, vs, amps, t0 = [], [], [], 0.0

    def add(t, v, a):
        nonlocal t0
        ts.append(t0 + t)
        vs.append(v)
        amps.append(a)
        t0 = float(ts[-1][-1]) + dt

    coasts = []
    for v_top, v_low in ((12.5, 15 / 3.6), (10.0, 8 / 3.6)):
        t = np.arange(0, 5, dt)
        add(t, np.zeros(t.size), np.full(t.size, 1.5))
        t = np.arange(0, 20, dt)
        add(t, v_top * t / t[-1], np.full(t.size, 45.0))
        tc, vc, _x = synth.truth_run(v_top, v_low, dt)
        coasts.append((t0, t0 + tc[-1], v_top, v_low))
        add(tc, vc, np.full(tc.size, 1.5))
        t = np.arange(0, 4, dt)
        add(t, np.maximum(v_low * (1 - t / t[-1]), 0.0), np.full(t.size, -15.0))
    t = np.arange(0, 5, dt)
    add(t, np.zeros(t.size), np.full(t.size, 1.5))
    t, v, amp = np.concatenate(ts), np.concatenate(vs), np.concatenate(amps)
    noisy = np.maximum(v + rng.normal(0, NOISE, t.size) * (v > 0), 0.0)
    return synth.telemetry(t, noisy, current=amp + rng.normal(0, 0.1, t.size), source="ride.csv"), coasts


def test_detect_finds_the_coasting_stretches_of_an_ordinary_ride(tmp_path, capsys):
    rng = np.random.default_rng(21)
    tel, coasts = _ordinary_ride(rng)
    found = cd.detect_segments(tel, PROFILE, "ride.csv", VEH)
    assert len(found) == 2
    for run, (start, end, v_top, v_low) in zip(found, coasts):
        assert run.speed_mps.max() == pytest.approx(v_top, abs=0.3)
        assert run.speed_mps.min() == pytest.approx(v_low, abs=0.3)
        assert run.t_s[-1] == pytest.approx(end - start - 2 * cd.EDGE_S, abs=0.3)
    fit = cd.fit_runs(VEH, found)
    assert abs(fit.c_a - C_A) < 3 * fit.sigma_c_a and abs(fit.c_r - C_R) < 3 * fit.sigma_c_r
    assert sum(fit.weights) == pytest.approx(1.0) and fit.weights[0] > fit.weights[1]  # the longer, faster one
    path = _write(tmp_path, "ride.csv", tel)
    out = tmp_path / "d.json"
    assert main(["coastdown", "--detect", path, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["runs"] == 2
    assert capsys.readouterr().out.count("weight in the fit") == 2
    # the same ride as a coast-down run is refused: it has traction in it
    assert main(["coastdown", path]) == 2


def test_a_logged_heater_cycling_is_no_traction():
    """A 1.5 kW heater switching on for 10 s mid-run raises the current by 31 A: with aux_power_w logged
    that is the heater's, not traction, and the run is kept whole; without the log it is refused."""
    t, v, _x = synth.truth_run(12.5, 5 / 3.6, 0.05)
    heater = np.where((t > 10.0) & (t < 20.0), 1500.0, 0.0)
    current = 1.5 + heater / 48.0
    run = cd.run_from_ride(synth.telemetry(t, v, current=current, aux_power_w=heater), PROFILE, "heat.csv", VEH)
    assert run.note == "" and run.t_s[-1] == pytest.approx(t[-1], abs=0.1)
    with pytest.raises(BiroInputError, match="traction"):
        cd.run_from_ride(synth.telemetry(t, v, current=current), PROFILE, "heat.csv", VEH)


@pytest.mark.parametrize("wind", [0.0, 1.2, -0.8])
def test_closed_form_and_integrator_agree(wind):
    """The two paths of the model (eq. 10 solved, RK4 on the same force) and the written-out Jacobian
    against finite differences: a slip in either derivation shows here."""
    t, v, _x = synth.truth_run(12.5, 15 / 3.6, 0.1)
    run = _run(t, v, heading=0.0)
    run.wind_cos = np.ones(t.size)
    v_cf, jac = cd._closed_form(VEH, run, 0.46, 0.032, 12.5, wind)
    v_rk = cd._rk4(VEH, run, np.array([0.46]), np.array([0.032]), np.array([12.5]), np.array([wind]))[0]
    np.testing.assert_allclose(v_cf, v_rk, atol=1e-9)
    base = np.array([0.46, 0.032, 12.5, wind])
    for c in range(4):
        h = 1e-6 * max(abs(base[c]), 1e-2)
        bumped = base.copy()
        bumped[c] += h
        fd = (cd._closed_form(VEH, run, *bumped)[0] - v_cf) / h
        np.testing.assert_allclose(jac[:, c], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_a_speed_dropout_is_left_out_not_fitted():
    """Two CAN dropouts reading 0 km/h and a spike: left out with a note, C_a as without them."""
    t, v, _x = synth.truth_run(12.5, 10 / 3.6, 0.05)
    rng = np.random.default_rng(8)
    clean = v + rng.normal(0, NOISE, t.size)
    bad = clean.copy()
    bad[[100, 101]] = 0.0
    bad[300] += 3.0
    ref = cd.fit_runs(VEH, [_run(t, clean)])
    fit = cd.fit_runs(VEH, [_run(t, bad)])
    assert fit.notes[0].startswith("3 outlying speed sample(s)")
    assert fit.c_a == pytest.approx(ref.c_a, abs=0.1 * ref.sigma_c_a)
    assert fit.rmse_speed_mps == pytest.approx(NOISE, rel=0.1)


def test_logged_motor_torque_is_traction_even_when_the_current_hides_it(tmp_path, capsys):
    """A torque log (extra column motor_torque_nm) catches traction the current does not show (a slow or
    filtered current log): 20 N·m for 10 s mid-run is refused; 2 N·m of sensor offset is not traction."""
    t, v, _x = synth.truth_run(12.5, 5 / 3.6, 0.05)
    limit = cd.torque_limit_nm(PROFILE, synth.MASS)
    assert limit == pytest.approx(0.2 * synth.MASS * 9.81 * 0.032 * 0.2526, rel=1e-9)  # Biro: hub motors, i = 1
    pushed = np.where((t > 8.0) & (t < 18.0), 20.0, 0.0)
    path = _write(tmp_path, "torque.csv", synth.telemetry(t, v, motor_torque_nm=pushed))
    assert main(["coastdown", path]) == 2
    assert "motor torque up to 20.0" in capsys.readouterr().err
    offset = _write(tmp_path, "offset.csv", synth.telemetry(t, v, motor_torque_nm=np.full(t.size, 2.0)))
    assert main(["coastdown", offset]) == 0
