"""`biro import FILE --preset tum-bmw-i3|leafspy [--map 'SRC=DEST_UNIT']... [--no-aux] --csv OUT.csv`.

Converts a real log into telemetry CSV (contract §1) with units and signs converted. Dropped
rows and emptied cells are reported on stderr (count and the first few, with line and reason)
and kept in the output's Telemetry.issues; a one-line summary goes to stdout.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from biro_core.importers import ALIASES, PRESETS, import_ride
from biro_core.telemetry import KNOWN, write_telemetry


def add_arguments(parser: argparse.ArgumentParser) -> None:
    aliases = ", ".join(k for k in ALIASES if k not in KNOWN)
    parser.add_argument("file", metavar="FILE", help="the log to convert (gzip is detected)")
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        default=None,
        help="source format: TUM BMW i3 trip (gzip, ';', latin-1) or LeafSpy CSV; none = generic CSV",
    )
    parser.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="SRC=DEST_UNIT",
        help=(
            "map a source column to a contract column or a unit alias (repeatable; overrides the "
            f"preset for that column). Aliases: {aliases}"
        ),
    )
    parser.add_argument(
        "--no-aux",
        action="store_true",
        help="leave heating/A-C power out of aux_power_w (the 'heating hidden' study)",
    )
    parser.add_argument("--csv", required=True, metavar="OUT.csv", help="telemetry CSV to write")


def run(args: argparse.Namespace) -> int:
    result = import_ride(args.file, preset=args.preset, map_entries=args.map, aux=not args.no_aux)
    tel = result.telemetry
    for note in result.notes:
        print(f"biro import: {note}", file=sys.stderr)
    write_telemetry(args.csv, tel)
    energy_kwh = 0.0
    if len(tel) > 1:
        p = tel.column("battery_voltage_v") * tel.column("battery_current_a")
        energy_kwh = float(np.trapezoid(p, tel.column("t_s"))) / 3.6e6
    dist_km = float(np.trapezoid(tel.column("speed_mps"), tel.column("t_s"))) / 1000.0 if len(tel) > 1 else 0.0
    print(
        f"{args.csv}: {len(tel)} rows, {tel.duration_s:.0f} s, {dist_km:.2f} km, battery energy "
        f"{energy_kwh:.3f} kWh, {len(tel.issues)} issue(s), aux: {tel.meta.get('aux_source', 'none')}"
    )
    return 0
