"""`biro dem LAT LON --dem DIR` and `biro elevation RIDE --dem DIR --csv OUT.csv [--plot OUT.png]`."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from biro_core.errors import BiroInputError, printable

# `biro` sub-commands of this module (entry-point group biro.commands in pyproject.toml): name -> help
HELP = {
    "dem": "terrain height from elevation tiles (§5)",
    "elevation": "fuse barometer, DEM and GNSS into altitude and slope (§5)",
}


def add_dem_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("lat", type=float, help="latitude, degrees north (WGS84)")
    parser.add_argument("lon", type=float, help="longitude, degrees east (WGS84)")
    parser.add_argument("--dem", required=True, metavar="DIR", help="folder of .hgt/.hgt.zip/GeoTIFF tiles")


def run_dem(args: argparse.Namespace) -> int:
    """Print the bilinear terrain height in metres; exit 2 (BiroInputError) when there is none."""
    from biro_elevation.dem import DemSource

    if not (-90.0 <= args.lat <= 90.0) or not (-180.0 <= args.lon <= 180.0):
        raise BiroInputError(f"coordinates ({args.lat}, {args.lon}) out of range (lat ±90, lon ±180)")
    dem = DemSource(_dem_folder(args.dem))
    print(f"{dem.height(args.lat, args.lon):.2f}")
    return 0


def _dem_folder(text: str) -> Path:
    """--dem names a folder of tiles: a file or a missing path is refused here, naming which it is."""
    path = Path(text)
    if not path.is_dir():
        what = "is a file, not a folder of elevation tiles" if path.exists() else "no such folder"
        raise BiroInputError(f"--dem {printable(text, 200)}: {what}")
    return path


def add_elevation_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ride", metavar="RIDE", help="telemetry CSV (contract §1), project rosbag2 bag or candump log")
    parser.add_argument(
        "--dem",
        metavar="DIR",
        help="folder of elevation tiles (optional: the fusion uses whatever the ride and the folder offer)",
    )
    parser.add_argument("--csv", required=True, metavar="OUT.csv", help="RIDE with altitude_m, slope, slope_std added")
    parser.add_argument(
        "--gpx",
        metavar="PROFILE.gpx",
        help="an outside elevation profile (route planner GPX with <ele>), matched to the track",
    )
    parser.add_argument("--plot", metavar="OUT.png", help="altitude of every source and of the fusion (Fig. 9)")
    parser.add_argument(
        "--online",
        action="store_true",
        help="forward filter only (as the node), instead of the forward-backward smoother",
    )


def run_elevation(args: argparse.Namespace) -> int:
    """Fuse the ride's elevation sources, write OUT.csv, report warnings on stderr."""
    import numpy as np

    from biro_core.ride import load_ride
    from biro_core.telemetry import write_telemetry
    from biro_elevation.dem import DemSource
    from biro_elevation.fusion import fuse_ride

    ride = Path(args.ride)
    if not ride.exists():
        raise BiroInputError(f"{printable(ride, 200)}: no such file")
    if args.gpx and not Path(args.gpx).is_file():
        raise BiroInputError(f"--gpx {printable(args.gpx, 200)}: " + (
            "is a folder, not a GPX file" if Path(args.gpx).is_dir() else "no such file"))
    dem = DemSource(_dem_folder(args.dem)) if args.dem else None
    tel = load_ride(ride)  # telemetry CSV, project bag or candump log
    for issue in tel.issues[:20]:
        print(f"biro elevation: {ride}: skipped {issue}", file=sys.stderr)
    cols = tel.columns
    if "t_s" not in cols or len(cols["t_s"]) == 0:
        raise BiroInputError(f"{ride}: no usable rows with t_s")
    profile = None
    if args.gpx:
        from biro_elevation.sources import read_gpx

        profile = read_gpx(args.gpx)
    res = fuse_ride(cols, dem, smooth=not args.online, profile=profile)
    for w in res.warnings:
        print(f"biro elevation: warning: {w}", file=sys.stderr)
    if not res.sources:
        raise BiroInputError(
            f"{ride}: no elevation source usable (pressure_pa, lat_deg/lon_deg with --dem, gnss_alt_m, elevation_m)"
        )
    out = dict(cols)
    out["altitude_m"] = np.asarray(res.altitude_m, float)
    out["slope"] = np.asarray(res.slope, float)
    out["slope_std"] = np.asarray(res.slope_std, float)
    write_telemetry(Path(args.csv), dataclasses.replace(tel, columns=out))
    if args.plot:
        from biro_elevation.plot import plot_profiles

        plot_profiles(cols, res, dem, Path(args.plot), title=ride.name)
    print(
        f"{ride.name}: {len(res.distance_m)} samples, {res.distance_m[-1]:.0f} m, sources "
        f"{'+'.join(res.sources)}; wrote {args.csv}" + (f" and {args.plot}" if args.plot else "")
    )
    return 0
