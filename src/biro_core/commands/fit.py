"""`biro fit RIDES... --profile P --out P2.yaml`: calibrate a profile's parameters on several rides."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from biro_core.effects import parse_effect_spec
from biro_core.fit import fit_profile, parse_free
from biro_core.model import Model
from biro_core.profile import load_profile, profile_from_dict
from biro_core.ride import load_ride, prepare_ride


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rides", nargs="+", metavar="RIDE", help="telemetry CSVs, bags or candump logs")
    parser.add_argument("--profile", required=True, help="the profile to start from (bundled name or YAML)")
    parser.add_argument("--out", required=True, metavar="P2.yaml", help="write the calibrated profile here")
    parser.add_argument(
        "--free",
        action="append",
        default=None,
        metavar="EFFECT[.PARAM]",
        help="what to fit (repeatable); default: every fittable parameter of the model",
    )
    parser.add_argument(
        "--add",
        action="append",
        default=[],
        metavar="EFFECT[:param=value,...]",
        help="add an effect to the profile's model first (e.g. one a diagnosis found)",
    )
    parser.add_argument("--name", default=None, help="name of the new profile (default: the old one)")


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    model = Model(profile)
    for text in args.add:
        spec = parse_effect_spec(text)
        model = model.with_effect(spec.name, spec.values)
    free = parse_free(model, args.free)
    rides = []
    for path in args.rides:
        tel = load_ride(path)
        rides.append((Path(path).name, prepare_ride(tel, profile)))
        print(f"read {path}: {rides[-1][1].duration_s:.0f} s", file=sys.stderr)
    result = fit_profile(model, rides, free, progress=lambda n: print(f"  … {n} evaluations", file=sys.stderr))
    data = profile.to_dict()
    data["name"] = args.name or profile.name
    data["model"] = result.model.names
    data["effects"] = {n: {k: round(v, 6) for k, v in result.model.values[n].items()} for n in result.model.names}
    new = profile_from_dict(data, source=args.out)  # validate before writing
    errs = np.array([r.energy_error_pct_after for r in result.rides])
    comment = (
        f"Calibrated by `biro fit` on {len(rides)} rides ({', '.join(n for n, _ in rides)}).\n"
        f"Fitted: {', '.join(f'{e}.{p}' for e, p in free)}.\n"
        f"Energy error after the fit: median {np.median(errs):+.2f} %, "
        f"p90 |error| {np.percentile(np.abs(errs), 90):.2f} %."
    )
    new.save(args.out, comment=comment)
    print(f"{'ride':<24} {'energy error before':>20} {'after':>8} {'RMSE before':>12} {'after':>8}")
    for r in result.rides:
        print(
            f"{r.name:<24} {r.energy_error_pct_before:>+19.2f}% {r.energy_error_pct_after:>+7.2f}% "
            f"{r.rmse_before_w:>11.0f}W {r.rmse_after_w:>7.0f}W"
        )
    for e, vals in result.values.items():
        for p, v in vals.items():
            print(f"{e}.{p}: {result.initial[e][p]:g} → {v:.6g}")
    if result.at_bound:
        print(f"at a bound (the rides push it to its physical limit): {', '.join(result.at_bound)}")
    print(f"wrote {args.out}")
    return 0
