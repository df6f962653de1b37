"""Write the virtual out-and-back drive over the Bayreuth DEM tile (N49E011) as a telemetry CSV.

    .venv/bin/python scripts/virtual_drive.py --dem ../shared/data/dem --csv bayreuth.csv [--seed 0]

A ride for trying `biro elevation` on terrain a DEM tile covers (`biro simulate` places its routes at
the paper's garage, 49.84 N 18.14 E, in tile N49E018, which the shared data does not hold). The ride is
`biro_elevation.virtual.virtual_drive`: 6 km from 49.9498 N 11.5752 E, barometer, GNSS and the
temperature with the Biro's sensor noise, heights from the tile itself. The true altitude and slope
go in two extra columns, `true_altitude_m` and `true_slope` (contract §1 keeps unknown columns and the
physics ignores them), so what `biro elevation` makes of the ride can be checked against them.
"""

from __future__ import annotations

import argparse
import sys

from biro_core.errors import BiroInputError, printable
from biro_core.telemetry import telemetry_from_columns, write_telemetry
from biro_elevation.dem import DemSource
from biro_elevation.virtual import virtual_drive


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dem", required=True, help="folder holding N49E011.hgt(.zip)")
    ap.add_argument("--csv", required=True, help="where to write the ride")
    ap.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    args = ap.parse_args(argv)
    try:
        vd = virtual_drive(DemSource(args.dem), seed=args.seed)
    except (BiroInputError, ValueError, OSError) as exc:
        print(f"virtual_drive: {printable(str(exc))} (the drive needs the tile N49E011 in --dem)", file=sys.stderr)
        return 2
    cols = dict(vd.columns)
    cols["true_altitude_m"] = vd.truth_altitude_m
    cols["true_slope"] = vd.truth_slope
    meta = {"vehicle": "biro", "ride_id": f"virtual-bayreuth-{args.seed}", "source": "scripts/virtual_drive.py"}
    write_telemetry(args.csv, telemetry_from_columns(cols, meta))
    t = vd.columns["t_s"]
    print(
        f"{args.csv}: {t.size} rows, {t[-1] - t[0]:.0f} s, {vd.truth_distance_m[-1] / 1000:.2f} km, "
        f"altitude {vd.truth_altitude_m.min():.1f}–{vd.truth_altitude_m.max():.1f} m (true)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
