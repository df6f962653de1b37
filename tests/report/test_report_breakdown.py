"""Energy by effect and the crew-mass study (paper Figs. 17-18) against analytic physics and the paper."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from biro_core.breakdown import crew_mass_study, energy_breakdown
from biro_core.cycles import load_cycle
from biro_core.model import RideInputs, default_model
from biro_core.simulate import simulate

G, M_CAR, R_WHEEL, C_R, C_A, AREA, RHO = 9.81, 369.0, 0.2526, 0.032, 0.46, 1.3, 1.2
C1, C2, R_I = 10.0, 0.0311, 0.019  # contract §2, the biro profile


def steady(speed: float, slope: float = 0.0, seconds: float = 100.0, crew: float = 80.0) -> RideInputs:
    t = np.arange(0.0, seconds + 1e-9, 0.1)
    n = t.size
    return RideInputs(
        t_s=t, speed=np.full(n, speed), accel=np.zeros(n), slope=np.full(n, slope), crew_mass_kg=crew, soc0=0.8
    )


@pytest.fixture(scope="module")
def paper_sim():
    return simulate(default_model(), load_cycle("paper-route"), crew_mass_kg=160.0)


def test_parts_add_up_to_the_battery_energy(paper_sim) -> None:
    """Σ ∫F·v + friction brake + drive loss + aux = ∫V·I (terminal); + I²R = ∫V_oc·I (cells)."""
    model = default_model().with_effect("aux_load", {"power_w": 120.0})
    bd = energy_breakdown(model, paper_sim)
    parts = bd["parts"]
    terminal = sum(v for k, v in parts.items() if k != "battery_loss")
    ev = model.evaluate(paper_sim.inputs)
    # the model's own terminal power V·I, integrated independently of the breakdown
    e_vi = float(np.trapezoid(ev.voltage * ev.current, ev.t_s))
    assert terminal == pytest.approx(e_vi, rel=1e-6)
    assert sum(parts.values()) == pytest.approx(bd["cell_energy_j"], rel=1e-6)
    # the cells' energy is what the SOC fell by (eq. 7)
    energy_j = 111.0 * 3600.0 * 44.4
    assert bd["cell_energy_j"] == pytest.approx((ev.soc[0] - ev.soc[-1]) * energy_j, rel=2e-3)
    assert parts["aux"] == pytest.approx(120.0 * paper_sim.t_s[-1], rel=1e-9)
    assert parts["friction_brake"] >= 0.0 and parts["drive_loss"] > 0.0 and parts["battery_loss"] > 0.0
    assert bd["recuperated_j"] < 0.0
    # rest to rest: the kinetic energy put in is all taken out again (inertia nets to ~0)
    assert abs(parts["inertia"]) < 1e-3 * bd["terminal_energy_j"]


@pytest.mark.parametrize("speed,slope", [(10.0, 0.0), (6.0, 0.04), (12.0, -0.01)])
def test_steady_drive_matches_the_analytic_breakdown(speed: float, slope: float) -> None:
    ride = steady(speed, slope)
    bd = energy_breakdown(default_model(), ride)
    p, T, m = bd["parts"], 100.0, M_CAR + 80.0
    alpha = math.atan(slope)
    f_roll = m * G * C_R * math.cos(alpha)
    f_aero = 0.5 * RHO * C_A * AREA * speed**2
    f_grade = m * G * math.sin(alpha)
    f = f_roll + f_aero + f_grade
    assert f > 0  # the motors drive throughout, no braking
    assert p["rolling"] == pytest.approx(f_roll * speed * T, rel=1e-9)
    assert p["aero"] == pytest.approx(f_aero * speed * T, rel=1e-9)
    assert p["grade"] == pytest.approx(f_grade * speed * T, rel=1e-9, abs=1e-6)
    assert p["inertia"] == 0.0 and p["friction_brake"] == 0.0
    loss = C1 * speed / R_WHEEL + C2 * (f * R_WHEEL) ** 2
    assert p["drive_loss"] == pytest.approx(loss * T, rel=1e-9)
    # I²R from eq. 6 solved by hand at the pack's OCV at 80 % SOC (12 cells × 4.00 V) — the SOC falls
    # by < 1 % over 100 s, so the OCV moves by < 0.1 %
    p_term = f * speed + loss
    v_oc = 12 * 4.00
    i = (v_oc - math.sqrt(v_oc * v_oc - 4 * R_I * p_term)) / (2 * R_I)
    assert p["battery_loss"] == pytest.approx(i * i * R_I * T, rel=5e-3)


def test_modifiers_are_leave_one_out_contributions() -> None:
    speed, T, m, dm, w = 10.0, 100.0, M_CAR + 80.0, 100.0, 3.0
    base = default_model()

    def terminal(f: float, v: float) -> float:
        return (f * v + C1 * v / R_WHEEL + C2 * (f * R_WHEEL) ** 2) * T

    f0 = m * G * C_R + 0.5 * RHO * C_A * AREA * speed**2
    bd = energy_breakdown(base.with_effect("extra_mass", {"mass_kg": dm}), steady(speed))
    assert bd["modifiers"]["extra_mass"] == pytest.approx(
        terminal(f0 + dm * G * C_R, speed) - terminal(f0, speed), rel=1e-6
    )
    # a pure headwind (no heading known): the air speed is v + w
    bd = energy_breakdown(base.with_effect("wind", {"speed_mps": w, "from_deg": 0.0}), steady(speed))
    f_w = m * G * C_R + 0.5 * RHO * C_A * AREA * (speed + w) ** 2
    assert bd["modifiers"]["wind"] == pytest.approx(terminal(f_w, speed) - terminal(f0, speed), rel=1e-6)
    assert "cold_road_load" not in bd["modifiers"]


def test_crew_mass_study_rises_with_mass_and_rolling_dominates() -> None:
    study = crew_mass_study("paper-route", masses=(0.0, 80.0, 160.0), lossless=True)
    totals = [r.total_mass_kg for r in study.rows]
    assert totals == [369.0, 449.0, 529.0]
    energies = [r.terminal_energy_j for r in study.rows]
    assert energies[0] < energies[1] < energies[2]
    for r in study.rows:
        # rolling = m·g·C_r·distance on these gentle slopes (cos α ≈ 1); the largest part by far
        assert r.parts["rolling"] == pytest.approx(r.total_mass_kg * G * C_R * r.distance_m, rel=0.01)
        assert max(r.parts, key=r.parts.get) == "rolling"
        # lossless with maximum recuperation: no friction braking, no drive or battery loss
        assert r.parts["friction_brake"] == pytest.approx(0.0, abs=1e-6 * r.terminal_energy_j)
        assert r.parts["drive_loss"] == 0.0 and r.parts["battery_loss"] == 0.0
    # paper Fig. 17 (lossless model, its route, crew of 160 kg): rolling resistance is 88 % of the consumption
    share = study.rows[2].share("rolling")
    print(f"rolling share, lossless, 529 kg: {100 * share:.1f} % (paper: 88 %)")
    assert share == pytest.approx(0.88, abs=0.05)


def test_loss_model_costs_more_than_lossless_and_still_rises_with_mass() -> None:
    loss = crew_mass_study("ece15", masses=(0.0, 160.0))
    ideal = crew_mass_study("ece15", masses=(0.0, 160.0), lossless=True)
    for a, b in zip(loss.rows, ideal.rows):
        assert a.terminal_energy_j > b.terminal_energy_j
    assert loss.rows[0].kwh_per_100km < loss.rows[1].kwh_per_100km


def biro(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def test_cli_writes_table_and_plot(tmp_path: Path) -> None:
    out_csv, out_png = tmp_path / "b.csv", tmp_path / "b.png"
    res = biro("breakdown", "--cycle", "ece15", "--lossless", "--csv", out_csv, "--plot", out_png)
    assert res.returncode == 0, res.stderr
    assert "rolling" in res.stdout and "kWh/100km" in res.stdout
    rows = list(csv.DictReader(out_csv.open()))
    assert [float(r["total_mass_kg"]) for r in rows] == [369.0, 449.0, 529.0]
    wh = [float(r["battery_energy_wh"]) for r in rows]
    assert wh == sorted(wh)
    # the CSV's parts add up to its battery energy (lossless: no battery loss)
    parts = ["inertia_wh", "rolling_wh", "aero_wh", "grade_wh", "friction_brake_wh", "drive_loss_wh", "aux_wh"]
    for r in rows:
        assert sum(float(r[k]) for k in parts) == pytest.approx(float(r["battery_energy_wh"]), rel=1e-4)
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--cycle", "nowhere.csv"], "unknown cycle"),
        (["--crew", "-5"], "--crew -5"),
        (["--cycle", "ece15", "--csv", "/no/such/dir/x.csv"], "folder does not exist"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args: list[str], needle: str) -> None:
    res = biro("breakdown", *args)
    assert res.returncode == 2
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr


def test_extra_mass_is_crew_mass_by_another_name() -> None:
    """80 kg of extra_mass with no crew drives exactly like an 80 kg crew (same total mass), and
    its leave-one-out contribution is close to what the 80 kg crew costs in the study."""
    crew = crew_mass_study("ece15", masses=(0.0, 80.0))
    extra = crew_mass_study("ece15", masses=(0.0,), effects=[("extra_mass", {"mass_kg": 80.0})])
    assert extra.rows[0].total_mass_kg == 449.0
    assert extra.rows[0].terminal_energy_j == pytest.approx(crew.rows[1].terminal_energy_j, rel=1e-9)
    cost_of_crew = crew.rows[1].terminal_energy_j - crew.rows[0].terminal_energy_j
    # leave-one-out is on the heavy car's trace; the study drives each mass on its own (the driver
    # lags a heavier car slightly), so the two agree closely, not exactly
    assert extra.rows[0].modifiers["extra_mass"] == pytest.approx(cost_of_crew, rel=0.03)


def test_cli_effect_option_prints_the_modifier(tmp_path: Path) -> None:
    out_csv = tmp_path / "w.csv"
    res = biro("breakdown", "--cycle", "ece15", "--crew", "80", "--effect", "wind:speed_mps=4", "--csv", out_csv)
    assert res.returncode == 0, res.stderr
    assert "wind (±)" in res.stdout
    row = next(csv.DictReader(out_csv.open()))
    assert float(row["wind_with_minus_without_wh"]) > 0.0  # a 4 m/s headwind costs energy
    res = biro("breakdown", "--cycle", "ece15", "--effect", "wind:speed_mps=99")
    assert res.returncode == 2 and "outside" in res.stderr
