"""`biro fleet DIR... --out OUT_DIR [--scheduler ADDRESS] [--workers N] [--profile P]` (contract §10).

`--demo N [--demo-rides M]` first writes a synthetic fleet of N cars × M rides with planted faults
(biro_fleet.demo) under OUT_DIR/demo-fleet and analyses it with any DIR given.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from biro_core.errors import BiroInputError, printable

HELP = {"fleet": "diagnose every ride of a fleet on Dask, track each car, flag changes (§10)"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dirs", nargs="*", metavar="DIR", help="folders of rides (CSV, bags, candump logs)")
    parser.add_argument("--out", required=True, metavar="OUT_DIR", help="rides.parquet, vehicles.parquet, report.html")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://HOST:8786")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local worker processes when no --scheduler (default: the CPU count)")
    parser.add_argument("--profile", default=None,
                        help="vehicle profile for every ride (default: each ride's 'vehicle')")
    parser.add_argument("--demo", type=int, default=None, metavar="N", help="first write a synthetic fleet of N cars")
    parser.add_argument("--demo-rides", type=int, default=20, metavar="M", help="rides per demo car (default 20)")
    parser.add_argument("--demo-faults", type=int, default=None, metavar="K",
                        help="demo cars with a planted fault (default: N/5, at least one of each of the 4 kinds)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the demo fleet")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


@dataclass
class FleetResult:
    rows: list[dict[str, Any]]
    cars: list[Any]  # history.CarHistory, ranked
    joint: dict[str, dict[str, Any]]
    stats: Any  # engine.RunStats
    scored: dict | None
    out_dir: Path


def make_demo(client, out_dir: Path, cars: int, rides: int, faults: int | None, seed: int) -> Path:
    """Write the synthetic fleet under out_dir/demo-fleet, one task per car."""
    from biro_fleet import demo

    if cars < 1 or rides < 2 * 3:
        raise BiroInputError(f"--demo {cars} --demo-rides {rides}: needs ≥ 1 car and ≥ 6 rides a car")
    root = out_dir / "demo-fleet"
    plans = demo.plan_fleet(cars, rides, faults, seed)
    for fut in [client.submit(demo.write_car, p, str(root), pure=False) for p in plans]:
        fut.result()
    demo.write_truth(plans, root)
    return root


def analyse_fleet(
    dirs: list[str | Path], out_dir: str | Path, scheduler: str | None = None, workers: int | None = None,
    profile: str | None = None, demo_cars: int | None = None, demo_rides: int = 20, demo_faults: int | None = None,
    seed: int = 0, progress: bool = True, client=None, on_result=None,
) -> FleetResult:
    """The whole command as a function (tests and the bench call it): cluster, rides, histories, outputs."""
    from biro_fleet import engine, history, report, tables
    from biro_fleet.demo import read_truth, score

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise BiroInputError(f"--out {printable(out, 200)}: is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if profile:
        from biro_core.profile import load_profile

        load_profile(profile)  # refuse a bad --profile before starting a cluster
    if not dirs and not demo_cars:
        raise BiroInputError("no DIR given (or --demo N for a synthetic fleet)")
    own = client is None
    if own:
        client = engine.open_client(scheduler, workers or os.cpu_count() or 1)
    try:
        dirs = list(dirs)
        if demo_cars:
            dirs.append(make_demo(client, out, demo_cars, demo_rides, demo_faults, seed))
        paths, other = engine.find_rides(dirs)
        if not paths:
            raise BiroInputError(f"no rides under {', '.join(printable(d, 120) for d in dirs)}")
        rows, stats = engine.analyse_rides(client, paths, out, profile, progress, on_result)
        stats.not_rides = [str(p) for p in other]
        cars = history.fleet_histories(rows)
        # each car's joint fit: its current rides (since its last flag), the latest JOINT_RIDES of them
        jobs = {c.vehicle_id: [str(r["path"]) for r in c.rows[c.regime_start:] if not r.get("error")]
                [-engine.JOINT_RIDES:] for c in cars}
        joint = engine.fit_cars(client, jobs, profile)
    finally:
        if own:
            engine.close_client(client)
    truth = None
    for d in dirs:
        t = read_truth(d) if Path(d).is_dir() else None
        if t:
            truth = t if truth is None else {
                "faults": {**truth["faults"], **t["faults"]}, "clean": truth["clean"] + t["clean"]}
    scored = score(truth, {c.vehicle_id: c.flags for c in cars}) if truth else None
    tables.write_table(tables.rides_table(rows), out / "rides.parquet")
    tables.write_table(tables.vehicles_table([tables.vehicle_row(c, joint.get(c.vehicle_id), k)
                                              for k, c in enumerate(cars, 1)]), out / "vehicles.parquet")
    failed = [r for r in rows if r.get("error")]
    report.write(out / "report.html", report.render(cars, joint, stats.line(), scored, failed))
    return FleetResult(rows, cars, joint, stats, scored, out)


def run_fleet(args: argparse.Namespace) -> int:
    res = analyse_fleet(args.dirs, args.out, args.scheduler, args.workers, args.profile, args.demo, args.demo_rides,
                    args.demo_faults, args.seed, progress=not args.no_progress)
    print(res.stats.line())
    if res.stats.not_rides:
        print(f"not rides (no reader claims them): {len(res.stats.not_rides)} files, e.g. "
              f"{printable(res.stats.not_rides[0], 160)}", file=sys.stderr)
    for r in res.rows:
        if r.get("error"):
            print(f"failed: {printable(r.get('path'), 160)}: {r['error']}", file=sys.stderr)
    flagged = [c for c in res.cars if c.flags]
    print(f"{len(res.cars)} cars, {len(flagged)} flagged")
    for c in flagged:
        for f in c.flags:
            print(f"  {c.vehicle_id}: {f.describe()}")
    if res.scored:
        s = res.scored
        print(f"planted faults: {len(s['found'])}/{s['planted']} found (start within 2 rides), "
              f"{len(s['wrong_kind'])} named wrong, {len(s['false_flags'])} false flag(s) on {s['clean']} clean cars")
    print(f"wrote {res.out_dir / 'rides.parquet'}, {res.out_dir / 'vehicles.parquet'}, {res.out_dir / 'report.html'}")
    return 0
