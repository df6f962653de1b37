"""`biro breakdown`: energy by effect over a cycle and the effect of crew mass (paper Figs. 17-18)."""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from biro_core.errors import BiroInputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cycle", default="paper-route", help="paper-route | ece15 | nedc | eudc | wltc1 | wmtc | wmtc1 | udds | CSV "
        "(default paper-route)"
    )
    parser.add_argument(
        "--lossless", action="store_true", help="the paper's lossless model (Fig. 4, maximum recuperation)"
    )
    parser.add_argument(
        "--crew",
        type=float,
        nargs="+",
        default=[0.0, 80.0, 160.0],
        metavar="KG",
        help="crew masses to compare (default 0 80 160: 369 / 449 / 529 kg in total)",
    )
    parser.add_argument(
        "--effect",
        action="append",
        default=[],
        metavar="EFFECT[:param=value,...]",
        help="add an effect to the car (e.g. wind:speed_mps=4); modifiers are shown with minus without",
    )
    parser.add_argument("--csv", metavar="OUT.csv", help="write the table (one row per crew mass)")
    parser.add_argument("--plot", metavar="OUT.png", help="write the figure (stacked bars, cumulative energy)")


def run(args: argparse.Namespace) -> int:
    from biro_core.breakdown import crew_mass_study, plot_study
    from biro_core.plots import png_bytes

    for kg in args.crew:
        if not (math.isfinite(kg) and 0.0 <= kg <= 2000.0):
            raise BiroInputError(f"--crew {kg:g}: expected kilograms, 0..2000")
    for opt, path in (("--csv", args.csv), ("--plot", args.plot)):
        if path and not Path(path).resolve().parent.is_dir():
            raise BiroInputError(f"{opt} {path}: the folder does not exist")
    from biro_core.effects import parse_effect_spec

    specs = [parse_effect_spec(text) for text in args.effect]
    study = crew_mass_study(
        args.cycle, masses=args.crew, lossless=args.lossless, effects=[(s.name, s.values) for s in specs]
    )
    print(format_study(study))
    if args.csv:
        rows = study.table()
        with open(args.csv, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: f"{v:.6g}" for k, v in r.items()})
    if args.plot:
        Path(args.plot).write_bytes(png_bytes(plot_study(study)))
    return 0


def format_study(study) -> str:
    """The two tables: energy by effect (Wh and share of the battery energy) and consumption by mass."""
    names = study.part_names()
    heads = [f"{r.total_mass_kg:.0f} kg" for r in study.rows]
    model = (
        "lossless (paper Fig. 4, max recuperation)" if study.lossless else "default: " + " ".join(study.model_effects)
    )
    lines = [f"cycle {study.cycle}, model {model}", "", "energy by effect, Wh (share of battery energy)"]
    lines.append(f"{'effect':<16}" + "".join(f"{h:>20}" for h in heads))
    for name in names:
        cells = "".join(
            f"{_z(r.parts.get(name, 0.0) / 3600):>10.2f} ({_z(100 * r.share(name)):5.1f} %)" for r in study.rows
        )
        lines.append(f"{name:<16}{cells}")
    lines.append(f"{'= cells':<16}" + "".join(f"{r.cell_energy_j / 3600:>20.2f}" for r in study.rows))
    lines.append(f"{'battery (V·I)':<16}" + "".join(f"{r.terminal_energy_j / 3600:>20.2f}" for r in study.rows))
    lines.append(f"{'recuperated':<16}" + "".join(f"{r.recuperated_j / 3600:>20.2f}" for r in study.rows))
    for name in study.rows[0].modifiers if study.rows else []:
        lines.append(
            f"{name + ' (±)':<16}"
            + "".join(f"{r.modifiers.get(name, 0.0) / 3600:>20.2f}" for r in study.rows)
            + "   battery energy with it minus without, same trace"
        )
    lines += [
        "",
        "crew mass study",
        f"{'crew kg':>8}{'total kg':>10}{'km':>8}{'Wh':>10}{'kWh/100km':>11}{'vs first':>10}",
    ]
    e0 = study.rows[0].terminal_energy_j if study.rows else math.nan
    for r in study.rows:
        lines.append(
            f"{r.crew_mass_kg:>8.0f}{r.total_mass_kg:>10.0f}{r.distance_m / 1000:>8.3f}"
            f"{r.terminal_energy_j / 3600:>10.2f}{r.kwh_per_100km:>11.3f}{100 * (r.terminal_energy_j / e0 - 1):>+9.1f}%"
        )
    lines += [
        "",
        "forces are ∫F·v (signed: descents and slowing down return energy); friction_brake is braking heat the",
        "motors did not recover; the parts add up to the cell energy, less battery_loss to the V·I energy.",
    ]
    lines += [f"note: {n}" for n in study.notes]
    return "\n".join(lines)


def _z(x: float) -> float:
    """Print −0.00 as 0.00: a part that rounds to zero has no sign worth showing."""
    return 0.0 if abs(x) < 5e-3 else x
