"""Write bags/sample_route.csv: the route file (contract §8) of the bundled sample ride, for `make demo`.

What a booking or a navigation app would know of that ride:
- distance every 5 m along the driven speed, lat/lon, ambient temperature and SOC at the start, crew and
  start time: from the ride itself (`routefile.route_from_ride`);
- stop lines where the ride stood at least 3 s (`stops=True`: the red lights of the ride);
- elevation and speed limits: the map's of the paper route it was simulated on (`route.paper_route`: the
  ride's GNSS altitude wanders ±15 m, a planner's elevation comes from a map; `cycles.paper_speed_limits`:
  the yard, corners, crossings, bump and U-turn), the lowest limit within each 5 m step so that a 4 m
  crossing is not lost between two rows.

    .venv/bin/python bags/make_sample_route.py [--log bags/sample_ride.log.gz] [--out bags/sample_route.csv]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from biro_core.cycles import paper_speed_limits
from biro_core.readers import load_ride
from biro_core.route import PAPER_LENGTH_M, paper_route
from biro_core.routefile import route_from_ride, write_route

STEP_M = 5.0
FINE_M = 0.25


def sample_route(log: Path):  # -> RouteFile
    tel = load_ride(log)
    route = route_from_ride(tel, step_m=STEP_M, stops=True)
    d = route.distance_m
    scale = PAPER_LENGTH_M / route.length_m  # the ride's odometer against the paper route's length (≈ 1)
    limits = np.empty(d.size)
    for i, x in enumerate(d):
        fine = np.arange(max(0.0, x - 0.5 * STEP_M), min(route.length_m, x + 0.5 * STEP_M) + 1e-9, FINE_M)
        limits[i] = float(np.min(paper_speed_limits(fine * scale)))
    route.columns["speed_limit_mps"] = limits
    road = paper_route()
    route.columns["elevation_m"] = np.interp(d * scale, road.distance_m, road.elevation_m)
    route.source = f"route of {log.name} (speed limits of the paper route)"
    return route


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parent
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(here / "sample_ride.log.gz"), help="the sample ride (candump log)")
    ap.add_argument("--out", default=str(here / "sample_route.csv"), help="the route file to write")
    args = ap.parse_args(argv)
    route = sample_route(Path(args.log))
    write_route(args.out, route)
    stops = int(np.nansum(route.columns["stop"]))
    print(f"{args.out}: {route.length_m:.1f} m, {route.distance_m.size} rows, {stops} stop line(s), "
          f"speed limits {route.columns['speed_limit_mps'].min() * 3.6:.0f}-"
          f"{route.columns['speed_limit_mps'].max() * 3.6:.0f} km/h")
    return 0


if __name__ == "__main__":
    sys.exit(main())
