"""The `drive_map` catalog entry (BMW i3 loss map) against analytic values, and `biro fit` recovering its
known parameters from rides made with them. No shared data needed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biro_core.cli import main
from biro_core.effects import RideState
from biro_core.model import Model
from biro_core.ops import NUMPY, SCALAR
from biro_core.profile import load_profile
from biro_core.telemetry import Telemetry, write_telemetry

TRUE = {"c0_w": 400.0, "c1_w_s_per_rad": 0.5, "c2_w_per_nm2": 0.09, "k_power": 0.07, "idle_power_w": 500.0}


def _model(**drive_map: float) -> Model:
    m = Model("bmw_i3", ["inertia", "road_load", "grade", "drive_map", "regen"])
    m.values["drive_map"].update(drive_map)
    return m


def test_loss_map_by_hand_driving_recuperating_and_standing():
    m = _model(gear_ratio=9.665, **TRUE)
    r, i = m.wheel_radius, 9.665
    st = RideState(speed=15.0, accel=0.8, slope=0.0)
    pt = m.point(st, 80.0, SCALAR)
    force = pt.motor_force
    p_mech = force * 15.0
    t_m, w_m = force * r / i, 15.0 / r * i
    loss = 400.0 + 0.5 * w_m + 0.09 * t_m**2 + 0.07 * abs(p_mech)
    assert pt.drive_loss == pytest.approx(loss, rel=1e-12)
    assert pt.terminal_power == pytest.approx(p_mech + loss + 500.0, rel=1e-12)
    # braking: the loss lowers what comes back, never below zero recuperation
    brake = m.point(RideState(speed=15.0, accel=-1.5, slope=0.0), 80.0, SCALAR)
    assert brake.motor_force < 0
    p_mech_b = brake.motor_force * 15.0
    assert brake.drive_power == pytest.approx(min(0.0, p_mech_b + brake.drive_loss), rel=1e-12)
    assert brake.drive_power > p_mech_b
    # standing: only the idle power
    still = m.point(RideState(speed=0.0, accel=0.0, slope=0.0), 80.0, SCALAR)
    assert still.terminal_power == pytest.approx(500.0)


def test_gear_ratio_one_and_no_extras_is_motor_losses():
    """drive_map(i = 1, c0 = k = idle = 0) is exactly the catalog's motor_losses (same c1, c2)."""
    v = np.linspace(0.0, 30.0, 61)
    a = np.sin(v)
    st = RideState(speed=v, accel=a, slope=np.zeros_like(v))
    dm = _model(gear_ratio=1.0, c0_w=0.0, c1_w_s_per_rad=3.0, c2_w_per_nm2=0.002, k_power=0.0, idle_power_w=0.0)
    ml = Model("bmw_i3", ["inertia", "road_load", "grade", "motor_losses", "regen"])
    ml.values["motor_losses"].update(c1_w_s_per_rad=3.0, c2_w_per_nm2=0.002)
    assert np.allclose(dm.point(st, 80.0, NUMPY).terminal_power, ml.point(st, 80.0, NUMPY).terminal_power)


def _ride(path, seed: int, model: Model, temp_c: float) -> None:
    """A 20-minute stop-and-go ride on rolling hills; battery power from `model`, plus 300 W of noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1200.0, 0.5)
    v = np.clip(9.0 + 8.0 * np.sin(2 * math.pi * t / (90.0 + 10 * seed)) + 3 * np.sin(t / 17.0), 0.0, None)
    phase = t % 300.0
    v *= np.clip(np.minimum((phase - 20.0) / 8.0, (300.0 - phase) / 8.0), 0.0, 1.0)  # a stop every 5 min
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.5)])
    z = 500.0 + 12.0 * np.sin(2 * math.pi * d / 3000.0 + seed)
    cols = {"t_s": t, "speed_mps": v, "elevation_m": z, "ambient_temp_c": np.full_like(t, temp_c)}
    tel = Telemetry(columns={**cols, "battery_voltage_v": np.full_like(t, 360.0), "battery_current_a": 0 * t},
                    meta={"vehicle": "bmw_i3", "crew_mass_kg": "80"})
    write_telemetry(path, tel)
    from biro_core.ride import load_ride, prepare_ride

    ride = prepare_ride(load_ride(path), model.profile)  # the same derived inputs the fit will see
    from biro_core.diagnose import terminal_power

    p = terminal_power(model, ride.inputs) + rng.normal(0.0, 300.0, t.size)
    tel.columns["battery_current_a"] = p / 360.0
    write_telemetry(path, tel, float_format={"battery_current_a": "%.4f", "speed_mps": "%.4f"})


def test_biro_fit_recovers_the_loss_map_and_road_load(tmp_path):
    truth = _model(gear_ratio=9.665, **TRUE)
    # f0, f1 are held in the fit below: the truth uses the start's values, so only the freed ones are tested
    truth.values["road_load"].update(f0_n=105.0, f1_n_s_per_m=6.6, f2_n_s2_per_m2=0.20)
    truth.values["inertia"]["rotating_mass_factor"] = 1.20
    paths = []
    for seed in range(4):
        p = tmp_path / f"ride{seed}.csv"
        _ride(p, seed, truth, 5.0 + 5 * seed)
        paths.append(str(p))
    start = load_profile("bmw_i3").to_dict()
    start["model"] = ["inertia", "road_load", "grade", "drive_map", "regen"]
    start["effects"]["drive_map"] = {"gear_ratio": 9.665, "c0_w": 0.0, "c1_w_s_per_rad": 0.0, "c2_w_per_nm2": 0.05,
                                     "k_power": 0.05, "idle_power_w": 300.0}
    start["effects"]["inertia"] = {"rotating_mass_factor": 1.05}
    start["effects"]["road_load"] = {"f0_n": 105.0, "f1_n_s_per_m": 6.6, "f2_n_s2_per_m2": 0.26}
    import yaml

    (tmp_path / "start.yaml").write_text(yaml.safe_dump(start), encoding="utf-8")
    out = tmp_path / "fitted.yaml"
    rc = main(["fit", *paths, "--profile", str(tmp_path / "start.yaml"), "--free", "inertia.rotating_mass_factor",
               "--free", "road_load.f2_n_s2_per_m2", "--free", "drive_map", "--out", str(out)])
    assert rc == 0
    got = load_profile(str(out)).effects
    assert got["inertia"]["rotating_mass_factor"] == pytest.approx(1.20, abs=0.02)
    assert got["road_load"]["f2_n_s2_per_m2"] == pytest.approx(0.20, rel=0.1)
    assert got["drive_map"]["idle_power_w"] == pytest.approx(500.0, abs=60.0)
    assert got["drive_map"]["k_power"] == pytest.approx(0.07, abs=0.015)
    assert got["drive_map"]["c2_w_per_nm2"] == pytest.approx(0.09, rel=0.3)
