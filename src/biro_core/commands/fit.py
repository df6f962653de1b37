"""`biro fit RIDES... --profile P --out P2.yaml`: calibrate a profile's parameters on several rides.

`biro fit RIDES... --profile P --rank [--json OUT.json]` instead diagnoses the rides jointly: which missing
catalog effect, with ONE set of values for all rides, explains them (`biro_core.diagnose.diagnose_rides`)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from biro_core.effects import parse_effect_spec
from biro_core.errors import BiroInputError
from biro_core.fit import fit_profile, parse_free
from biro_core.model import Model
from biro_core.profile import load_profile, profile_from_dict
from biro_core.ride import load_ride, prepare_ride


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rides", nargs="+", metavar="RIDE", help="telemetry CSVs, bags or candump logs")
    parser.add_argument("--profile", required=True, help="the profile to start from (bundled name or YAML)")
    parser.add_argument("--out", metavar="P2.yaml", help="write the calibrated profile here (required unless --rank)")
    parser.add_argument(
        "--rank",
        action="store_true",
        help="rank the missing catalog effects jointly over the rides (one value set for all) instead of fitting",
    )
    parser.add_argument("--json", metavar="OUT.json", help="with --rank: write the ranking as JSON")
    parser.add_argument(
        "--loss",
        default="linear",
        choices=["linear", "soft_l1", "huber", "cauchy"],
        help="least-squares loss; a robust one limits badly logged stretches (default linear)",
    )
    parser.add_argument(
        "--f-scale", type=float, default=1000.0, metavar="W", help="robust loss scale, W (default 1000)"
    )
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
    if not args.rank and not args.out:
        raise BiroInputError("--out P2.yaml is required (or --rank to diagnose the rides jointly)")
    if not (args.f_scale > 0 and math.isfinite(args.f_scale)):
        raise BiroInputError(f"--f-scale {args.f_scale:g}: must be a positive number of watts")
    free = None if args.rank else parse_free(model, args.free)
    rides = []
    for path in args.rides:
        tel = load_ride(path)
        rides.append((Path(path).name, prepare_ride(tel, profile)))
        print(f"read {path}: {rides[-1][1].duration_s:.0f} s", file=sys.stderr)
    if args.rank:
        return _rank(model, rides, args.json)
    result = fit_profile(
        model, rides, free, progress=lambda n: print(f"  … {n} evaluations", file=sys.stderr),
        loss=args.loss, f_scale_w=args.f_scale,
    )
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


def _rank(model: Model, rides: list, json_out: str | None) -> int:
    from biro_core.diagnose import diagnose_rides

    ranked = diagnose_rides(rides, model)
    print(f"{'candidate':<16} {'significant':>11} {'ΔBIC':>8} {'held-out gain':>14} {'rides better':>13}  params")
    for c in ranked:
        params = ", ".join(f"{k}={v:.4g}" for k, v in c.params.items())
        print(
            f"{c.effect:<16} {str(c.significant):>11} {c.delta_bic:>8.0f} {100 * c.heldout_gain:>13.1f}% "
            f"{c.rides_improved_heldout:>6}/{c.rides_judged:<6}  {params}"
        )
    if json_out:
        data = {
            "model": {"effects": model.names},
            "rides": [n for n, _ in rides],
            "candidates": [c.to_json() for c in ranked],
        }
        Path(json_out).write_text(json.dumps(data, indent=2, allow_nan=False), encoding="utf-8")
    return 0
