"""Energy by effect over a ride and the crew-mass study (paper Figs. 17-18).

The breakdown is an exact bookkeeping of `Model.point`'s pipeline, so the parts add up to the
battery energy by construction (trapezoid integration is linear; the test checks it to 1e-6):

    terminal energy  ∫P_bat dt = Σ_forces ∫F·v dt + friction_brake + drive_loss + aux
    cell energy      ∫V_oc·I dt = terminal energy + battery_loss (I²·R_i)

- forces (rolling, aero, grade, inertia, road_load): ∫F·v dt, signed. F is positive opposing
  motion, so a climb or a speed-up costs (> 0) and a descent or a slow-down returns (< 0).
- friction_brake ≥ 0: the braking work the friction brakes turned into heat, −∫F_friction·v dt.
  The negative force work above counts all braking as returned; this puts back what was not.
- drive_loss ≥ 0 mostly: what motors + inverters cost beyond the mechanical power,
  ∫(P_drive − F_motor·v) dt. While recuperating the loss is capped at the recovered power (the
  model's `min(0, ·)`): a motor never draws power to brake.
- aux: auxiliary power (the aux_load effect and a logged `aux_power_w`).
- battery_loss: I²·R_i inside the pack (eq. 6), not seen at the terminals.

Informative, not summands: `recuperated` (≤ 0, energy returned to the battery, already inside the
force terms) and the modifiers' leave-one-out contributions (wind, extra_mass, cold_road_load act
through other forces: energy with the effect minus energy without, on the same speed trace).
Energies in J inside; the CLI prints Wh and kWh/100 km.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biro_core.model import Evaluation, Model, RideInputs, default_model, lossless_model
from biro_core.numerics import integrate

MODIFIERS = ("wind", "extra_mass", "cold_road_load")
SUMMANDS_AFTER_FORCES = ("friction_brake", "drive_loss", "aux", "battery_loss")


def _inputs_of(sim_or_inputs: Any) -> RideInputs:
    """RideInputs from a RideInputs, a SimResult, a PreparedRide or anything with `.inputs`."""
    if isinstance(sim_or_inputs, RideInputs):
        return sim_or_inputs
    inputs = getattr(sim_or_inputs, "inputs", None)
    if isinstance(inputs, RideInputs):
        return inputs
    raise TypeError(f"energy_breakdown needs RideInputs or an object with .inputs, got {type(sim_or_inputs).__name__}")


def parts_of(ev: Evaluation) -> dict[str, float]:
    """The summands of the identity above for one evaluation (J): `Evaluation.energy_by_effect`."""
    return ev.energy_by_effect()


def energy_breakdown(model: Model, sim_or_inputs: Any) -> dict[str, Any]:
    """Energy by effect of `model` along a ride (a SimResult, RideInputs or PreparedRide), in J.

    Returns {"parts": {name: J} (sum = cell_energy_j), "by_effect": the parts plus "recuperated" and the
    modifiers, flat, for display (not a sum), "terminal_energy_j", "cell_energy_j",
    "recuperated_j" (≤ 0), "modifiers": {name: J with − without}, "distance_m", "duration_s",
    "over_demand_samples"}. The model is evaluated on the ride's inputs (its speed trace), so a
    lossless model can be compared with the loss model on the same drive."""
    inputs = _inputs_of(sim_or_inputs)
    ev = model.evaluate(inputs)
    parts = parts_of(ev)
    terminal = ev.battery_energy_j
    modifiers: dict[str, float] = {}
    for name in MODIFIERS:
        if model.has(name):
            modifiers[name] = terminal - model.without(name).evaluate(inputs).battery_energy_j
    t = inputs.t_s
    recuperated = ev.recuperated_j
    return {
        "parts": parts,
        # every figure by name, for display (not a sum: recuperation is inside the forces already)
        "by_effect": {**parts, "recuperated": recuperated, **modifiers},
        "terminal_energy_j": terminal,
        "cell_energy_j": integrate(ev.ideal_power, t),
        "recuperated_j": recuperated,
        "modifiers": modifiers,
        "distance_m": integrate(inputs.speed, t),
        "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
        "over_demand_samples": int(np.count_nonzero(ev.over_demand)),
    }


@dataclass
class CrewRow:
    """One crew mass of the study: totals and the breakdown (J, m)."""

    crew_mass_kg: float
    total_mass_kg: float
    distance_m: float
    terminal_energy_j: float
    cell_energy_j: float
    parts: dict[str, float]
    recuperated_j: float
    modifiers: dict[str, float] = field(default_factory=dict)  # leave-one-out, J
    cumulative_t_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    cumulative_distance_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    cumulative_energy_j: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def kwh_per_100km(self) -> float:
        return self.terminal_energy_j / 3.6e6 / (self.distance_m / 1e5) if self.distance_m > 0 else math.nan

    def share(self, name: str) -> float:
        """The part `name` as a fraction of the terminal (battery) energy."""
        return self.parts.get(name, 0.0) / self.terminal_energy_j if self.terminal_energy_j else math.nan


@dataclass
class CrewStudy:
    """The crew-mass study (paper Fig. 18): one row per crew mass, same cycle, same driver."""

    cycle: str
    model_effects: list[str]
    lossless: bool
    rows: list[CrewRow]
    notes: list[str] = field(default_factory=list)

    def part_names(self) -> list[str]:
        names: list[str] = []
        for row in self.rows:
            for k in row.parts:
                if k not in names:
                    names.append(k)
        return names

    def table(self) -> list[dict[str, float]]:
        """Rows as flat dicts (Wh, kWh/100 km, shares) for printing and CSV."""
        out = []
        for r in self.rows:
            d: dict[str, float] = {
                "crew_mass_kg": r.crew_mass_kg,
                "total_mass_kg": r.total_mass_kg,
                "distance_km": r.distance_m / 1000.0,
                "battery_energy_wh": r.terminal_energy_j / 3600.0,
                "cell_energy_wh": r.cell_energy_j / 3600.0,
                "kwh_per_100km": r.kwh_per_100km,
                "recuperated_wh": r.recuperated_j / 3600.0,
            }
            for name in self.part_names():
                d[f"{name}_wh"] = r.parts.get(name, 0.0) / 3600.0
            for name in self.part_names():
                d[f"{name}_share"] = r.share(name)
            for name, e in r.modifiers.items():
                d[f"{name}_with_minus_without_wh"] = e / 3600.0
            out.append(d)
        return out


def crew_mass_study(
    cycle: Any,
    masses: Sequence[float] = (0.0, 80.0, 160.0),
    lossless: bool = False,
    model: Model | None = None,
    soc0: float = 0.8,
    effects: Sequence[tuple[str, dict[str, float]]] = (),
) -> CrewStudy:
    """Drive `cycle` (a name for `load_cycle` or a Cycle) with the PID driver once per crew mass.

    The vehicle is the profile's 369 kg plus the crew (369 / 449 / 529 kg for the defaults); the car
    is the default model, or the paper's lossless model (Fig. 4, maximum recuperation) with
    `lossless`, plus `effects` ((name, values) pairs, e.g. a wind or extra mass whose leave-one-out
    contribution is then reported per row). Each row's breakdown is of the simulated ride through
    the same model."""
    from biro_core.cycles import load_cycle
    from biro_core.simulate import simulate

    cyc = load_cycle(cycle) if isinstance(cycle, str) else cycle
    if model is None:
        model = lossless_model() if lossless else default_model()
    for name, values in effects:
        model = model.with_effect(name, values)
    rows = []
    notes = list(getattr(cyc, "notes", []) or [])
    for crew in masses:
        sim = simulate(model, cyc, crew_mass_kg=float(crew), soc0=soc0)
        bd = energy_breakdown(model, sim)
        ev = sim.evaluation
        from biro_core.numerics import cumulative_trapezoid

        if bd["over_demand_samples"]:
            notes.append(f"crew {crew:g} kg: {bd['over_demand_samples']} samples beyond the battery's limits")
        rows.append(
            CrewRow(
                crew_mass_kg=float(crew),
                total_mass_kg=float(np.mean(np.asarray(sim.evaluation.point.mass_kg, dtype=float))),
                distance_m=float(sim.distance[-1]),
                terminal_energy_j=bd["terminal_energy_j"],
                cell_energy_j=bd["cell_energy_j"],
                parts=bd["parts"],
                recuperated_j=bd["recuperated_j"],
                modifiers=bd["modifiers"],
                cumulative_t_s=sim.t_s,
                cumulative_distance_m=sim.distance,
                cumulative_energy_j=cumulative_trapezoid(ev.battery_power, sim.t_s),
            )
        )
    return CrewStudy(getattr(cyc, "name", str(cycle)), model.names, lossless, rows, notes)


def plot_study(study: CrewStudy):
    """Fig. 17-like stacked bars of the energy by effect per crew mass, and Fig. 18-like cumulative
    battery energy over distance per crew mass with kWh/100 km bars. Returns a matplotlib Figure."""
    from biro_core.plots import bin_mean_trace, new_figure, stacked_bars

    fig, (ax1, ax2, ax3) = new_figure(14.0, 4.4, 1, 3)
    labels = [f"{r.total_mass_kg:.0f} kg" for r in study.rows]
    parts = {name: [r.parts.get(name, 0.0) / 3600.0 for r in study.rows] for name in study.part_names()}
    top = max((abs(r.cell_energy_j) for r in study.rows), default=1.0) / 3600.0
    parts = {k: v for k, v in parts.items() if any(abs(x) > 0.002 * top for x in v)}  # < 0.2 %: not drawn
    stacked_bars(ax1, labels, parts)
    ax1.plot(
        range(len(study.rows)),
        [r.cell_energy_j / 3600.0 for r in study.rows],
        "k_",
        ms=30,
        mew=2,
        label="battery (cells)",
    )
    ax1.set_ylabel("energy, Wh")
    ax1.set_title(f"energy by effect, {study.cycle}" + (" (lossless)" if study.lossless else ""))
    ax1.legend(fontsize=7, loc="upper left", ncols=2)
    for r in study.rows:
        d, e = bin_mean_trace(r.cumulative_distance_m / 1000.0, r.cumulative_energy_j / 3600.0)
        ax2.plot(d, e, label=f"{r.total_mass_kg:.0f} kg (crew {r.crew_mass_kg:.0f})")
    ax2.set_xlabel("distance, km")
    ax2.set_ylabel("battery energy, Wh")
    ax2.set_title("effect of crew mass (cf. paper Fig. 18)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    vals = [r.kwh_per_100km for r in study.rows]
    ax3.bar(labels, vals, color="#4e79a7")
    for i, x in enumerate(vals):
        ax3.text(i, x, f"{x:.2f}", ha="center", va="bottom", fontsize=9)
    ax3.set_ylabel("kWh/100 km")
    ax3.set_title("consumption")
    return fig
