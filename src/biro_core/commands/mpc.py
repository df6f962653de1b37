"""`biro mpc` (contract §7): the eco-driving MPC in closed loop on the virtual car, beside the PID."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from biro_core.commands.simulate import build_virtual_car
from biro_core.cycles import load_cycle
from biro_core.errors import BiroInputError
from biro_core.mpc.closedloop import LoopRun, LoopSettings, run_loop, summary
from biro_core.plots import bin_mean_trace, new_figure, png_bytes
from biro_core.simulate import telemetry_columns
from biro_core.telemetry import telemetry_from_columns, write_telemetry

PLOT_HORIZONS_S = (5.0, 10.0, 15.0)  # paper Figs. 13-15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycle", required=True, help="paper-route | ece15 | nedc | eudc | wltc1 | wmtc | wmtc1 | "
                        "udds | a cycle CSV | a recorded ride's telemetry CSV (its own speed is the reference)")
    parser.add_argument("--mode", choices=("track", "eco"), default="track",
                        help="track: follow the cycle's speed; eco: least battery energy within ±band (default track)")
    parser.add_argument("--horizon", type=float, default=15.0, metavar="S", help="prediction horizon, s (default 15)")
    parser.add_argument("--dt", type=float, default=0.2, metavar="S", help="control step, s (default 0.2)")
    parser.add_argument("--band", type=float, default=3.0, metavar="KMH",
                        help="eco: allowed speed deviation from the cycle's, km/h (default 3)")
    parser.add_argument("--plant-effect", action="append", default=[], metavar="EFFECT[:param=value,...]",
                        help="an effect (or changed parameters) of the car that the controller's model does not know "
                        "(repeatable), e.g. rolling:c_r=0.035")
    parser.add_argument("--plant-crew-mass", type=float, default=None, metavar="KG",
                        help="the car's crew mass, kg (the controller assumes the profile's)")
    parser.add_argument("--profile", default="biro", help="vehicle profile: a bundled name or a YAML file")
    parser.add_argument("--json", metavar="OUT.json", help="write the figures (contract §7)")
    parser.add_argument("--csv", metavar="OUT.csv", help="write the MPC's ride as telemetry CSV, with "
                        "reference_speed_mps and advised_speed_mps")
    parser.add_argument("--plot", metavar="OUT.png", help="traction power, energy and speed, PID against MPC, for "
                        "the 5, 10 and 15 s horizons (paper Figs. 13-15; runs the loop for each)")


def run(args: argparse.Namespace) -> int:
    if args.plant_crew_mass is not None and not 0.0 <= args.plant_crew_mass <= 1000.0:
        raise BiroInputError(f"--plant-crew-mass {args.plant_crew_mass:g} kg is outside 0..1000")
    settings = LoopSettings(mode=args.mode, horizon_s=args.horizon, dt_s=args.dt, band_kmh=args.band)
    settings.check()
    plant = build_virtual_car(args.profile, args.plant_effect, [])
    cycle = load_cycle(args.cycle)
    loop = run_loop(cycle, plant, settings, plant_crew_mass_kg=args.plant_crew_mass)
    result = summary(loop)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    if args.csv:
        write_csv(args.csv, loop)
    if args.plot:  # paper Figs. 13-15: the same loop for the 5, 10 and 15 s horizons (and the one asked for)
        loops = {h: loop if h == settings.horizon_s else run_loop(
            cycle, plant, LoopSettings(args.mode, h, args.dt, args.band), plant_crew_mass_kg=args.plant_crew_mass)
            for h in sorted({*PLOT_HORIZONS_S, settings.horizon_s})}
        Path(args.plot).write_bytes(plot(list(loops.values())))
    pid = result["pid"]
    print(f"{cycle.name}, {args.mode}, horizon {args.horizon:g} s, dt {args.dt:g} s: {result['steps']} steps, "
          f"{result['failed_steps']} failed, step {result['step_ms']['median']:.2f} ms median / "
          f"{result['step_ms']['p95']:.2f} ms p95")
    print(f"MPC: battery {result['battery_energy_wh']:.1f} Wh, speed RMSE {result['speed_rmse_kmh']:.2f} km/h, "
          f"{result['distance_m']:.0f} m (reference {result['reference_distance_m']:.0f} m), "
          f"band violations {result['band_violation_s']:.1f} s, stops within {result['max_stop_error_m']:.2f} m")
    print(f"PID: battery {pid['battery_energy_wh']:.1f} Wh, speed RMSE {pid['speed_rmse_kmh']:.2f} km/h, "
          f"{pid['distance_m']:.0f} m; the MPC saves {result['saving_vs_pid_pct']:.1f} % of the PID's energy"
          if result["saving_vs_pid_pct"] is not None else "")
    for note in cycle.notes:
        print(f"note: {note}")
    return 0


def write_csv(path: str, loop: LoopRun) -> None:
    """The MPC's ride as telemetry CSV (contract §1) plus the reference and the advice."""
    columns = telemetry_columns(loop.mpc)
    columns["reference_speed_mps"] = loop.mpc.target_speed
    columns["advised_speed_mps"] = loop.advised_speed()
    meta = {"vehicle": loop.driver.phys.model.profile.name, "crew_mass_kg": f"{loop.mpc.crew_mass_kg:g}",
            "ride_id": f"mpc-{loop.settings.mode}-{loop.cycle.name}", "source": "biro mpc"}
    write_telemetry(path, telemetry_from_columns(columns, meta))


def plot(loops: list[LoopRun]) -> bytes:
    """Paper Figs. 13-15: speed, traction power and battery energy over time, PID against MPC, one column
    per horizon."""
    fig, axes = new_figure(5.0 * len(loops) + 1.0, 7.5, rows=3, cols=len(loops))
    cols = len(loops)
    for j, loop in enumerate(loops):
        ax_v, ax_p, ax_e = axes[j], axes[cols + j], axes[2 * cols + j]
        label = f"MPC ({loop.settings.mode})"
        for sim, name, color in ((loop.pid, "PID", "#d9731a"), (loop.mpc, label, "#1f3b73")):
            ev = sim.evaluation
            traction = np.asarray(ev.point.wheel_force, dtype=float) * sim.speed
            energy = np.concatenate([[0.0], np.cumsum(0.5 * (ev.battery_power[1:] + ev.battery_power[:-1])
                                                      * np.diff(sim.t_s))]) / 3600.0
            t, v, p = bin_mean_trace(sim.t_s, sim.speed * 3.6, traction / 1000.0)
            ax_v.plot(t, v, color=color, lw=0.9, label=name)
            ax_p.plot(t, p, color=color, lw=0.8, label=name)
            ax_e.plot(sim.t_s, energy, color=color, lw=1.0, label=f"{name}: {energy[-1]:.1f} Wh")
        t, ref = bin_mean_trace(loop.mpc.t_s, loop.mpc.target_speed * 3.6)
        ax_v.plot(t, ref, color="#888888", lw=0.7, ls="--", label="cycle")
        ax_v.set_title(f"{loop.cycle.name}, horizon {loop.settings.horizon_s:g} s")
        ax_e.set_xlabel("time, s")
        for ax in (ax_v, ax_p, ax_e):
            ax.legend(loc="upper left", fontsize=7)
            ax.grid(alpha=0.3)
    axes[0].set_ylabel("speed, km/h")
    axes[cols].set_ylabel("traction power, kW")
    axes[2 * cols].set_ylabel("battery energy, Wh")
    return png_bytes(fig)
