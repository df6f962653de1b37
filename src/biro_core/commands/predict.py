"""`biro predict` (contract §8): the ride's battery energy and range before it is driven, refined while driving."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError, printable
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.routefile import read_route


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--route", required=True, metavar="ROUTE.csv", help="the route file (contract §8)")
    parser.add_argument("--history", nargs="*", default=[], metavar="RIDE",
                        help="past rides of this vehicle (telemetry CSV, bag, CAN log); none: physics only")
    parser.add_argument("--ride", metavar="RIDE", help="the ride as driven along the route: checkpoints at 10-90 %%")
    parser.add_argument("--profile", default=None,
                        help="vehicle profile (default: the route's 'vehicle', else the first ride's, else biro)")
    parser.add_argument("--family", default="knn", choices=("knn", "gbt", "linear"),
                        help="speed-model family (default knn)")
    parser.add_argument("--json", metavar="OUT.json", help="write the prediction as JSON")
    parser.add_argument("--plot", metavar="OUT.png", help="plot the prediction (needs --ride for the online part)")


def run(args: argparse.Namespace) -> int:
    from biro_core.predict import Predictor, checkpoints, history_ride
    from biro_core.ride import load_ride

    route = read_route(args.route)
    for issue in route.issues[:20]:
        print(f"{printable(args.route, 200)}: {issue} (row skipped)", file=sys.stderr)
    if len(route.issues) > 20:
        print(f"{printable(args.route, 200)}: {len(route.issues) - 20} more rows skipped", file=sys.stderr)
    tels = [load_ride(p) for p in args.history]
    ride_tel = load_ride(args.ride) if args.ride else None
    name = args.profile or route.vehicle or (tels[0].vehicle if tels else None) or "biro"
    model = Model(load_profile(name))
    history = []
    for path, tel in zip(args.history, tels, strict=True):
        try:
            history.append(history_ride(tel, model))
        except BiroInputError as exc:  # one unusable past ride (too short, no speed) costs only itself
            print(f"history {printable(path, 200)} left out: {exc}", file=sys.stderr)
    predictor = Predictor(model, family=args.family).fit(history)
    plan = predictor.plan(route)
    out: dict = {"route_distance_m": round(route.length_m, 1), "before": plan.before.to_json(), "online": []}
    online = []
    if ride_tel is not None:
        online, measured = checkpoints(predictor, plan, ride_tel)
        out["online"] = [{"fraction": e.fraction, "t_s": round(e.t_s, 1), **e.to_json()} for e in online]
        out["measured_energy_wh"] = round(measured / 3600.0, 1)
    out["notes"] = plan.notes + [f"route: {len(route.issues)} row(s) reported and skipped"] * bool(route.issues)
    b = plan.before
    print(f"route {route.length_m / 1000:.2f} km, profile {model.profile.name}, {len(history)} history ride(s)")
    print(f"before the ride: {b.energy_j / 3600:.0f} Wh [{b.p05_j / 3600:.0f}, {b.p95_j / 3600:.0f}]"
          + (f", range {b.range_km:.0f} km" if b.range_km is not None else ""))
    for e in online:
        print(f"  at {e.fraction * 100:.0f} % (t {e.t_s:.0f} s): {e.energy_j / 3600:.0f} Wh "
              f"[{e.p05_j / 3600:.0f}, {e.p95_j / 3600:.0f}]")
    if "measured_energy_wh" in out:
        print(f"measured: {out['measured_energy_wh']:.0f} Wh")
    for note in plan.notes:
        print(f"note: {note}")
    if args.json:
        _write(args.json, json.dumps(out, indent=1) + "\n")
    if args.plot:
        from biro_core.predict.plots import plot_prediction

        driven = None
        if ride_tel is not None:
            from biro_core.numerics import cumulative_trapezoid

            t, v = ride_tel.column("t_s"), ride_tel.column("speed_mps")
            driven = (cumulative_trapezoid(np.nan_to_num(v), t), v)
        plot_prediction(args.plot, plan, online, out.get("measured_energy_wh"), driven)
    return 0


def _write(path: str, text: str) -> None:
    p = Path(path)
    if p.is_dir():
        raise BiroInputError(f"cannot write {printable(p, 200)}: it is a folder; give a file name")
    try:
        p.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BiroInputError(f"cannot write {printable(p, 200)}: {printable(exc.strerror or exc)}") from None
