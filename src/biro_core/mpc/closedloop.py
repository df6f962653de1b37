"""`biro mpc`'s closed loop (contract §7): the MPC and the PID drive the same virtual car on one cycle.

The car (`plant`) is a `Model` that may differ from the controller's (`--plant-effect`,
`--plant-crew-mass`); the controller knows only the profile's default model and crew. Both drivers
go through `biro_core.simulate.simulate`, so the car, its limits and the energy bookkeeping
(`Model.evaluate`) are one code. The figures are the contract's JSON fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biro_core.cycles import Cycle
from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.mpc.driver import MpcDriver
from biro_core.mpc.eco import MIN_HORIZON_S, EcoMpc, EcoSettings, offline_optimum
from biro_core.mpc.physics import Conditions, MpcPhysics
from biro_core.mpc.reference import KMH, Reference, reachable
from biro_core.mpc.tracking import TrackingMpc
from biro_core.numerics import integrate
from biro_core.simulate import SimResult, simulate

MAX_SIM_DT = 0.1  # the car is simulated at most this coarse; the controller holds its force in between
J_PER_WH = 3600.0


@dataclass
class LoopSettings:
    """What `biro mpc` is asked for (SI inside; the band in km/h as on the command line)."""

    mode: str = "track"
    horizon_s: float = 15.0
    dt_s: float = 0.2
    band_kmh: float = 3.0
    soc0: float = 0.8
    budget_s: float | None = None  # None: half the control step
    eco: EcoSettings | None = None  # the eco planner's settings (None: its defaults)

    def check(self) -> None:
        if self.mode not in ("track", "eco"):
            raise BiroInputError(f"--mode {self.mode!r}: expected track or eco")
        if not 0.05 <= self.dt_s <= 1.0:
            raise BiroInputError(f"--dt {self.dt_s:g} s is outside 0.05..1")
        if not self.dt_s <= self.horizon_s <= 60.0:
            raise BiroInputError(f"--horizon {self.horizon_s:g} s is outside {self.dt_s:g}..60 (at least one step)")
        if self.mode == "eco" and self.horizon_s < MIN_HORIZON_S - 1e-9:
            raise BiroInputError(f"--horizon {self.horizon_s:g} s is too short for --mode eco (at least "
                                 f"{MIN_HORIZON_S:g} s: a shorter plan sees no gain in keeping up, and misses stops)")
        if not 0.1 <= self.band_kmh <= 30.0:
            raise BiroInputError(f"--band {self.band_kmh:g} km/h is outside 0.1..30")


@dataclass
class LoopRun:
    """One closed loop: the MPC's ride, its step log, and the PID's ride on the same car."""

    settings: LoopSettings
    cycle: Cycle
    reference: Reference  # the cycle within the controller's idea of the car's reach
    mpc: SimResult
    pid: SimResult
    driver: MpcDriver

    def advised_speed(self) -> np.ndarray:
        """The controller's advised speed on the ride's time base (held between its steps)."""
        log = self.driver.log
        idx = np.clip(np.searchsorted(np.asarray(log.t_s), self.mpc.t_s, side="right") - 1, 0, len(log.t_s) - 1)
        return np.asarray(log.advised_speed)[idx]


def controller_for(settings: LoopSettings, physics: MpcPhysics, ref: Reference):
    if settings.mode == "track":
        return TrackingMpc(physics, ref, settings.horizon_s, settings.dt_s)
    return EcoMpc(physics, ref, settings.horizon_s, settings.dt_s, soc=settings.soc0, settings=settings.eco)


def sim_step(dt: float) -> float:
    """The car's step: the control step divided into whole steps of at most MAX_SIM_DT."""
    return dt / math.ceil(dt / MAX_SIM_DT - 1e-9)


def run_loop(cycle: Cycle, plant: Model, settings: LoopSettings, controller_model: Model | None = None,
             plant_crew_mass_kg: float | None = None, controller=None) -> LoopRun:
    """Drive `cycle` with the MPC and with the PID on the car `plant`. The controller's model is the
    plant's profile default unless given; `controller` replaces the one `settings` would build."""
    settings.check()
    model = controller_model or Model(plant.profile)
    physics = MpcPhysics(model, Conditions.for_model(model))
    ref = reachable(Reference(cycle, band_mps=settings.band_kmh * KMH), physics)
    ctl = controller or controller_for(settings, physics, ref)
    h = sim_step(settings.dt_s)
    driver = MpcDriver(ctl, physics, ref, h, budget_s=settings.budget_s)
    mpc = simulate(plant, cycle, crew_mass_kg=plant_crew_mass_kg, soc0=settings.soc0, dt=h, driver=driver)
    pid = simulate(plant, cycle, crew_mass_kg=plant_crew_mass_kg, soc0=settings.soc0, dt=h)
    return LoopRun(settings, cycle, ref, mpc, pid, driver)


# --- the figures ------------------------------------------------------------------------------------


def band_violation_s(sim: SimResult, ref: Reference) -> float:
    """Time outside ±band of the reference while it moves (the reference within the car's reach)."""
    lo, hi = ref.band(sim.t_s)
    tol = 0.01 * KMH
    out = ((sim.speed < lo - tol) | (sim.speed > hi + tol)) & ~ref.standing(sim.t_s)
    return float(np.sum(out) * np.median(np.diff(sim.t_s)))


def max_stop_error_m(sim: SimResult, ref: Reference) -> float:
    """The largest distance between where the car stands and where the reference stands, over the
    reference's stops (its middle instant: the car must have stopped and not yet left)."""
    errors = [abs(float(np.interp(0.5 * (t0 + t1), sim.t_s, sim.distance)) - d) for t0, t1, d in ref.stops()]
    return max(errors, default=0.0)


def traction_energy_j(sim: SimResult) -> float:
    """∫ max(0, F_wheel·v) dt: the mechanical energy the drive put on the road."""
    pt = sim.evaluation.point
    power = np.maximum(np.asarray(pt.wheel_force, dtype=float) * sim.speed, 0.0)
    return integrate(power, sim.t_s)


def ride_figures(sim: SimResult, ref: Reference) -> dict:
    return {
        "speed_rmse_kmh": round(sim.tracking()["rmse_mps"] / KMH, 4),
        "battery_energy_wh": round(sim.evaluation.battery_energy_j / J_PER_WH, 3),
        "distance_m": round(float(sim.distance[-1]), 2),
        "band_violation_s": round(band_violation_s(sim, ref), 2),
        "max_stop_error_m": round(max_stop_error_m(sim, ref), 3),
    }


def energy_by_effect_wh(sim: SimResult) -> dict[str, float]:
    return {k: round(v / J_PER_WH, 3) for k, v in sim.evaluation.energy_by_effect().items()}


def summary(run: LoopRun) -> dict:
    """The contract §7 JSON (and a few figures more: savings, energy by effect, the fallback's causes)."""
    s, log = run.settings, run.driver.log
    ms = np.asarray(log.step_ms)
    mine = ride_figures(run.mpc, run.reference)
    pid = ride_figures(run.pid, run.reference)
    e_mpc, e_pid = mine["battery_energy_wh"], pid["battery_energy_wh"]
    by_mpc, by_pid = energy_by_effect_wh(run.mpc), energy_by_effect_wh(run.pid)
    reasons = sorted({r for r in log.reasons if r})
    return {
        "mode": s.mode, "horizon_s": s.horizon_s, "dt_s": s.dt_s, "steps": int(ms.size),
        "failed_steps": int(np.sum(log.failed)),
        "step_ms": {"median": round(float(np.median(ms)), 3), "p95": round(float(np.percentile(ms, 95)), 3),
                    "max": round(float(np.max(ms)), 3)},
        "speed_rmse_kmh": mine["speed_rmse_kmh"], "band_violation_s": mine["band_violation_s"],
        "max_stop_error_m": mine["max_stop_error_m"], "distance_m": mine["distance_m"],
        "reference_distance_m": round(float(run.reference.d[-1]), 2),
        "battery_energy_wh": e_mpc, "traction_energy_wh": round(traction_energy_j(run.mpc) / J_PER_WH, 3),
        "pid": {**pid, "traction_energy_wh": round(traction_energy_j(run.pid) / J_PER_WH, 3)},
        "cycle": run.cycle.name, "cycle_distance_m": round(run.cycle.distance_m, 2), "band_kmh": s.band_kmh,
        "saving_vs_pid_pct": round(100.0 * (e_pid - e_mpc) / e_pid, 3) if e_pid > 0 else None,
        "saving_by_effect_wh": {k: round(by_pid[k] - by_mpc.get(k, 0.0), 3) for k in by_pid},
        "failure_reasons": reasons[:5],
    }


def offline_limit(cycle: Cycle, plant: Model, settings: LoopSettings, plant_crew_mass_kg: float | None = None,
                  eco: EcoSettings | None = None) -> tuple[SimResult, Reference]:
    """The offline optimum of the eco problem on the car itself (its true model), driven: the car's
    tracking MPC follows the optimal speeds, so its energy is on the same footing as the loops'."""
    crew = plant.profile.vehicle["crew_mass_kg"] if plant_crew_mass_kg is None else plant_crew_mass_kg
    physics = MpcPhysics(plant, Conditions.for_model(plant, crew))
    ref = reachable(Reference(cycle, band_mps=settings.band_kmh * KMH), physics)
    t, v = offline_optimum(physics, ref, settings.dt_s, settings.soc0, eco)
    best = Cycle(f"{cycle.name}-optimum", t, v, cycle.route)
    best_ref = Reference(best)
    h = sim_step(settings.dt_s)
    tracker = TrackingMpc(physics, best_ref, 5.0, settings.dt_s)
    driver = MpcDriver(tracker, physics, best_ref, h, budget_s=1.0)
    return simulate(plant, best, crew_mass_kg=crew, soc0=settings.soc0, dt=h, driver=driver), ref
