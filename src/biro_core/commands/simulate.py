"""`biro simulate` (contract §4): a ride of the virtual car, as telemetry CSV and optionally CAN."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime

import numpy as np

from biro_core import plugins
from biro_core.cycles import load_cycle
from biro_core.effects import parse_effect_spec
from biro_core.errors import BiroInputError
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.simulate import simulate, telemetry_columns
from biro_core.telemetry import telemetry_from_columns, write_telemetry

CAN_LOG_WRITER_GROUP = "biro.can_log_writer"  # write_ride_log(path, columns, meta) -> frames written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cycle", required=True, help="paper-route | ece15 | nedc | eudc | wltc1 | wmtc | wmtc1 | udds | "
        "a CSV with t_s,speed_mps[,elevation_m]"
    )
    parser.add_argument(
        "--effect",
        action="append",
        default=[],
        metavar="EFFECT[:param=value,...]",
        help="switch on a catalog effect in the virtual car (repeatable): this hides it from the model",
    )
    parser.add_argument(
        "--drop", action="append", default=[], metavar="EFFECT", help="remove an effect of the profile's model"
    )
    parser.add_argument("--profile", default="biro", help="vehicle profile: a bundled name or a YAML file")
    parser.add_argument(
        "--crew-mass", type=float, default=None, metavar="KG", help="driver + passengers (default: profile's)"
    )
    parser.add_argument(
        "--soc0", type=float, default=80.0, metavar="PCT", help="state of charge at the start, %% (default 80)"
    )
    parser.add_argument(
        "--ambient-temp", type=float, default=15.0, metavar="C", help="outside temperature, °C (default 15)"
    )
    parser.add_argument(
        "--battery-temp", type=float, default=None, metavar="C",
        help="the pack's temperature, °C (constant; logged as battery_temp_c; default: none, its effects inactive)",
    )
    parser.add_argument("--noise", choices=("default", "none"), default="default", help="sensor noise and quantization")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the sensor noise")
    parser.add_argument("--dt", type=float, default=0.1, help="simulation and output step, s (default 0.1)")
    parser.add_argument("--csv", required=True, metavar="OUT.csv", help="write the ride as telemetry CSV (contract §1)")
    parser.add_argument("--can", metavar="OUT.log", help="also write the ride as a candump log in the project's DBC")


def build_virtual_car(profile: str, effects: list[str], drops: list[str]) -> Model:
    """The profile's default model, plus --effect, less --drop (contract §4)."""
    model = Model(load_profile(profile))
    for name in drops:
        model = model.without(parse_effect_spec(name).name)
    for text in effects:
        spec = parse_effect_spec(text)
        model = model.with_effect(spec.name, spec.values)
    return model


def simulated_ride(
    cycle_spec: str,
    effects: list[str] = (),
    drops: list[str] = (),
    profile: str = "biro",
    crew_mass_kg: float | None = None,
    soc0_pct: float = 80.0,
    ambient_temp_c: float = 15.0,
    noise: bool = True,
    seed: int = 0,
    dt: float = 0.1,
    battery_temp_c: float | None = None,
):
    """One simulated ride as the car would log it: (Telemetry, SimResult, virtual car)."""
    if not 0.0 <= soc0_pct <= 100.0:
        raise BiroInputError(f"--soc0 {soc0_pct:g} is outside 0..100 %")
    if crew_mass_kg is not None and not 0.0 <= crew_mass_kg <= 1000.0:
        raise BiroInputError(f"--crew-mass {crew_mass_kg:g} kg is outside 0..1000")
    if not 0.005 <= dt <= 1.0:
        raise BiroInputError(f"--dt {dt:g} s is outside 0.005..1")
    if battery_temp_c is not None and not -40.0 <= battery_temp_c <= 80.0:  # ride.py's plausible range
        raise BiroInputError(f"--battery-temp {battery_temp_c:g} °C is outside -40..80")
    model = build_virtual_car(profile, list(effects), list(drops))
    cycle = load_cycle(cycle_spec)
    sim = simulate(model, cycle, crew_mass_kg=crew_mass_kg, soc0=soc0_pct / 100.0, dt=dt, ambient_temp_c=ambient_temp_c,
                   battery_temp_c=battery_temp_c)
    columns = telemetry_columns(sim)
    if noise:
        from biro_core.sensors import apply_sensor_noise

        columns = apply_sensor_noise(columns, np.random.default_rng(seed), wheel_radius_m=model.wheel_radius)
    meta = {
        "vehicle": model.profile.name,
        "crew_mass_kg": f"{sim.crew_mass_kg:g}",
        "ride_id": f"sim-{cycle.name}-seed{seed}",
        "start_utc": datetime(2026, 1, 1, tzinfo=UTC).isoformat(),
        "source": "biro simulate",
        "noise": "default" if noise else "none",
    }
    return telemetry_from_columns(columns, meta), sim, model


def run(args: argparse.Namespace) -> int:
    tel, sim, model = simulated_ride(
        args.cycle, args.effect, args.drop, args.profile, args.crew_mass, args.soc0, args.ambient_temp,
        args.noise == "default", args.seed, args.dt, args.battery_temp,
    )
    write_telemetry(args.csv, tel)
    if args.can:
        # the CAN side is biro_can_bridge's, above the core: it registers its log writer (biro_core.plugins)
        write_ride_log = plugins.first(CAN_LOG_WRITER_GROUP)
        if write_ride_log is None:
            raise BiroInputError(f"--can {args.can}: writing CAN logs needs the biro_can_bridge package (entry point "
                                 f"group {CAN_LOG_WRITER_GROUP}); reinstall biro (`pip install -e .`)")
        ride = dict(tel.columns)
        ride["wheel_torque_nm"] = np.asarray(sim.evaluation.point.motor_force) * model.wheel_radius
        write_ride_log(args.can, ride, tel.meta)
    cycle_name = tel.meta["ride_id"].split("-seed")[0].removeprefix("sim-")
    track = sim.tracking()
    ev = sim.evaluation
    print(
        f"{cycle_name}: {sim.t_s[-1]:.0f} s, {sim.distance[-1] / 1000:.2f} km, battery energy "
        f"{ev.battery_energy_j / 3.6e6 * 1000:.1f} Wh, SOC {100 * ev.soc[0]:.1f} → {100 * ev.soc[-1]:.1f} %, "
        f"speed RMSE {track['rmse_mps'] * 3.6:.2f} km/h where the car keeps up"
    )
    spans = sim.cannot_keep_up_spans()
    if spans:
        total = sum(b - a for a, b in spans)
        print(
            f"the car cannot keep up with the cycle for {total:.0f} s in {len(spans)} stretches "
            f"(top speed {model.profile.vehicle['top_speed_mps'] * 3.6:.0f} km/h, "
            f"{model.profile.vehicle['max_drive_power_w'] / 1000:.0f} kW): "
            + ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in spans[:8])
            + (" …" if len(spans) > 8 else "")
        )
    if ev.over_demand.any():
        print(f"warning: the pack cannot deliver the demand in {int(ev.over_demand.sum())} samples", file=sys.stderr)
    for note in sim.notes:
        print(f"note: {note}", file=sys.stderr)
    return 0
