"""`biro diagnose` (contract §3): compare model and measurement, rank the missing effects."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from biro_core.effects import parse_effect_spec
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.ride import load_ride, prepare_ride


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "ride", metavar="RIDE", help="telemetry CSV, a rosbag2 bag recorded by the project, or a candump log"
    )
    parser.add_argument("--drop", action="append", default=[], metavar="EFFECT", help="remove an effect from the model")
    parser.add_argument(
        "--add",
        action="append",
        default=[],
        metavar="EFFECT[:param=value,...]",
        help="add an effect; without values its parameters are fitted on this ride",
    )
    parser.add_argument(
        "--profile", default=None, help="vehicle profile (default: the ride's 'vehicle' metadata, else biro)"
    )
    parser.add_argument("--json", metavar="OUT.json", help="write the diagnosis as JSON")
    parser.add_argument("--report", metavar="OUT.html", help="write the HTML report")


def build_model(profile_name: str, drops: list[str], adds: list[str]) -> tuple[Model, list[tuple[str, dict]]]:
    model = Model(load_profile(profile_name))
    for text in drops:
        model = model.without(parse_effect_spec(text).name)
    # contract §3: default − drops + adds, so `--drop X --add X` is the model without X plus X (fitted
    # on the ride, or with the values given): how a user re-fits an effect of the profile.
    additions = [(spec.name, spec.values) for spec in map(parse_effect_spec, adds)]
    return model, additions


def diagnose_file(path, drops=(), adds=(), profile: str | None = None):
    """Load RIDE, build the model (profile's default − drops + adds) and diagnose: (Diagnosis, Telemetry)."""
    from biro_core.diagnose import diagnose

    for text in list(drops) + list(adds):  # validate the effects before reading a large ride
        parse_effect_spec(text)
    tel = load_ride(path)
    model, additions = build_model(profile or tel.vehicle or "biro", list(drops), list(adds))
    ride = prepare_ride(tel, model.profile)
    return diagnose(ride, model, additions), tel


def run(args: argparse.Namespace) -> int:
    result, tel = diagnose_file(args.ride, args.drop, args.add, args.profile)
    data = result.to_json()
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2, allow_nan=False), encoding="utf-8")
    if args.report:
        from biro_core.report import write_report

        write_report(result, args.report)
    print(summary(data))
    for issue in tel.issues[:5]:
        print(f"skipped: {issue}", file=sys.stderr)
    if len(tel.issues) > 5:
        print(f"skipped: … {len(tel.issues) - 5} more rows", file=sys.stderr)
    return 0


def summary(data: dict) -> str:
    fit = data["fit"]
    lines = [
        f"model: {' '.join(data['model']['effects'])}",
        f"battery energy: measured {fit['measured_energy_wh']} Wh, modeled {fit['modeled_energy_wh']} Wh "
        f"({_pct(fit['energy_error_pct'])}); power RMSE {fit['rmse_power_w']} W",
    ]
    for a in data["added"]:
        lines.append(
            f"added {a['effect']} {a['params']}: RMSE {a['rmse_power_w_before']} → {a['rmse_power_w_after']} W, "
            f"energy error {_pct(a['energy_error_pct_before'])} → {_pct(a['energy_error_pct_after'])}"
        )
    sig = [c for c in data["candidates"] if c["significant"]]
    if sig:
        best = sig[0]
        lines.append(
            f"missing effect: {best['effect']} {best['params']} — RMSE after {best['rmse_power_w_after']} W, "
            f"energy error after {_pct(best['energy_error_pct_after'])}; try --add {best['effect']}"
        )
    else:
        lines.append("no missing effect is supported by this ride")
    for c in data["candidates"][:6]:
        mark = "*" if c["significant"] else " "
        lines.append(f" {mark} {c['effect']:<16} {c['reason']}")
    lines += [f"note: {n}" for n in data["notes"]]
    return "\n".join(lines)


def _pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:+.1f} %"
