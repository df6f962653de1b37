"""The closed loop on the virtual car: tracking under plant mismatch, eco within band and stops, saving
energy against the PID on the same car, the fallback under forced solver failures, force limits."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.cycles import load_cycle
from biro_core.driver import DriveLimits
from biro_core.model import Model
from biro_core.mpc.closedloop import LoopSettings, run_loop, summary
from biro_core.mpc.physics import Conditions, MpcPhysics
from biro_core.mpc.plan import SolveFailure
from biro_core.mpc.reference import Reference, reachable
from biro_core.mpc.tracking import TrackingMpc


@pytest.fixture(scope="module")
def tracking_run(plant):
    return run_loop(load_cycle("ece15"), plant, LoopSettings(mode="track", horizon_s=5.0, budget_s=1.0))


@pytest.fixture(scope="module")
def eco_run(cycle, plant):
    return run_loop(cycle, plant, LoopSettings(mode="eco", horizon_s=8.0, budget_s=2.0))


def test_tracking_under_mismatch_beats_the_goal_and_the_pid(tracking_run):
    out = summary(tracking_run)
    assert out["failed_steps"] == 0
    assert out["speed_rmse_kmh"] <= 0.15  # issue 10's goal, where the car can keep up with ECE-15
    assert out["speed_rmse_kmh"] < out["pid"]["speed_rmse_kmh"]
    assert out["steps"] == int(round(195.0 / 0.2)) + 1


def test_tracking_keeps_the_distance_so_a_heavy_plant_stops_where_the_cycle_stops(cycle):
    # 150 kg more than the model knows: at full drive the car cannot follow the accelerations the model thinks it
    # can, so tracking the speed alone stopped it 7 m short of the second stop; the distance gap is closed as well
    plant = Model("biro").with_effect("extra_mass", {"mass_kg": 150.0}).with_effect("rolling", {"c_r": 0.02})
    out = summary(run_loop(cycle, plant, LoopSettings(mode="track", horizon_s=5.0, budget_s=2.0)))
    assert out["failed_steps"] == 0
    assert out["max_stop_error_m"] <= 1.0  # contract §7
    assert out["pid"]["max_stop_error_m"] > 1.0  # the same car, driven by the PID on the speed: not a soft case


def test_applied_forces_stay_within_the_profiles_limits(tracking_run, eco_run):
    lim = DriveLimits.from_profile(Model("biro").profile)
    for run in (tracking_run, eco_run):
        f = np.asarray(run.driver.log.force)
        assert f.max() <= lim.max_force_n + 1e-9 and f.min() >= -lim.max_brake_force_n - 1e-9
        sim = run.mpc
        drive = sim.accel_pedal > 0
        assert np.all(sim.accel_pedal <= 1.0) and np.all(sim.brake_pedal <= 1.0)
        assert np.all(~(drive & (sim.brake_pedal > 0)))


def test_a_plan_never_exceeds_the_drive_and_brake_limits():
    """Asked for a start far beyond the car (0 -> 45 km/h at once) and then a stop from there, every force
    of the plan is at or inside the drive force available at its speed and the brake force."""
    model = Model("biro")
    phys = MpcPhysics(model, Conditions.for_model(model))
    from biro_core.cycles import Cycle

    ref = Reference(Cycle("wall", np.array([0.0, 0.2, 6.0, 6.2, 30.0]), np.array([0.0, 12.5, 12.5, 0.0, 0.0])))
    lim = phys.limits
    for v0, t0 in ((0.0, 0.0), (12.0, 5.5)):
        plan = TrackingMpc(phys, ref, 15.0, 0.2).solve(v0, 0.0, t0, 0.0, 0.0)
        avail = np.array([lim.drive_force_available(max(v, 0.0)) for v in plan.speed[:-1]])
        assert np.all(plan.force <= avail + 1.0)  # the bound is taken at the nominal speeds: ≤ 1 N apart
        assert np.all(plan.force >= -lim.max_brake_force_n - 1e-9)
    assert plan.force.min() == pytest.approx(-lim.max_brake_force_n)  # the stop uses the full brake


def test_eco_keeps_band_stops_and_distance_and_saves_energy(eco_run, cycle, plant):
    out = summary(eco_run)
    assert out["failed_steps"] == 0
    assert out["band_violation_s"] <= 1.0
    assert out["max_stop_error_m"] <= 1.0
    assert abs(out["distance_m"] - out["reference_distance_m"]) <= 1.0
    # it stands where the cycle stands, as long (after one control step to come to rest)
    sim, ref = eco_run.mpc, eco_run.reference
    for t0, t1, _d in ref.stops():
        inside = (sim.t_s >= t0 + 0.4) & (sim.t_s <= t1)
        assert np.all(sim.speed[inside] <= 0.05), (t0, t1)
    track = summary(run_loop(cycle, plant, LoopSettings(mode="track", horizon_s=8.0, budget_s=1.0)))
    assert out["battery_energy_wh"] < out["pid"]["battery_energy_wh"]
    assert out["battery_energy_wh"] < track["battery_energy_wh"]
    # the hard stops brake beyond the regen limit: the saving comes first from less friction braking
    assert out["saving_by_effect_wh"]["friction_brake"] > 0.0


def test_a_forced_solver_failure_gives_the_fallback_and_is_counted(cycle, plant):
    model = Model("biro")
    phys = MpcPhysics(model, Conditions.for_model(model))
    ref = reachable(Reference(cycle), phys)

    class Flaky(TrackingMpc):
        def solve(self, v0, d0, t0, bias_n, f_prev):
            if int(round(t0 / self.dt)) % 4 == 1:
                raise SolveFailure("forced for the test")
            return super().solve(v0, d0, t0, bias_n, f_prev)

    run = run_loop(cycle, plant, LoopSettings(horizon_s=5.0, budget_s=1.0), controller=Flaky(phys, ref, 5.0, 0.2))
    out = summary(run)
    steps = out["steps"]
    assert out["failed_steps"] == len(range(1, steps, 4))
    assert out["failure_reasons"] == ["forced for the test"]
    assert out["speed_rmse_kmh"] < 0.5  # the shifted plan carries the car through

    class Broken(TrackingMpc):
        def solve(self, *args):
            raise SolveFailure("always")

    run = run_loop(cycle, plant, LoopSettings(horizon_s=5.0), controller=Broken(phys, ref, 5.0, 0.2))
    out = summary(run)
    assert out["failed_steps"] == out["steps"]
    assert out["speed_rmse_kmh"] < 1.5  # no plan ever: the PID on the model's resistances drives


def test_an_overrun_counts_as_a_failure(cycle, plant):
    run = run_loop(cycle, plant, LoopSettings(horizon_s=5.0, budget_s=0.0))
    out = summary(run)
    assert out["failed_steps"] == out["steps"]
    assert "budget" in out["failure_reasons"][0]


def test_a_cycle_that_ends_in_motion_is_driven_to_its_end(plant):
    """A recorded ride may stop recording at speed: the plan must not slow down for an end it cannot see
    past (the reference goes on at its last speed), so both modes cover the cycle's distance."""
    from biro_core.cycles import Cycle

    cyc = Cycle("ends-moving", np.array([0.0, 10.0, 20.0]), np.array([0.0, 6.0, 6.0]))  # m/s
    for mode in ("track", "eco"):
        out = summary(run_loop(cyc, plant, LoopSettings(mode=mode, horizon_s=5.0, budget_s=2.0)))
        assert abs(out["distance_m"] - out["reference_distance_m"]) <= 1.5, mode
        assert out["band_violation_s"] <= 0.5, mode
