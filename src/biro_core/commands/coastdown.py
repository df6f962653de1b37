"""`biro coastdown RUN... [--profile P] [--json OUT.json] [--plot OUT.png]` (contract §9).

C_a and C_r fitted jointly over coast-down runs (`biro_core.coastdown`), with σ, their correlation
and the runs still to drive for C_a to ±0.02 at 95 %."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from biro_core import coastdown
from biro_core.errors import BiroInputError
from biro_core.profile import load_profile
from biro_core.ride import load_ride


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="coast-down runs: telemetry CSVs, bags or candump logs")
    parser.add_argument("--profile", default="biro", help="vehicle profile (bundled name or YAML; default biro)")
    parser.add_argument("--json", metavar="OUT.json", help="write the result as JSON (contract §9)")
    parser.add_argument("--plot", metavar="OUT.png", help="speed measured and fitted, residuals, 95 %% ellipse")
    parser.add_argument("--detect", action="store_true",
                        help="the RUNs are ordinary rides: fit the stretches with no traction found in them")


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    veh = coastdown.vehicle_of(profile)
    runs = []
    for path in args.runs:
        name = Path(path).name
        if args.detect:
            found = coastdown.detect_segments(load_ride(path), profile, name, veh)
            print(f"read {path}: {len(found)} coast-down segment(s)", file=sys.stderr)
            runs += found
            continue
        runs.append(coastdown.run_from_ride(load_ride(path), profile, name, veh))
        r = runs[-1]
        print(f"read {path}: {r.t_s[-1]:.1f} s, {3.6 * r.speed_mps[0]:.0f} → {3.6 * r.speed_mps[-1]:.0f} km/h"
              + (f"; {r.note}" if r.note else ""), file=sys.stderr)
    if not runs:
        raise BiroInputError(f"no stretch without traction of at least {coastdown.MIN_SEGMENT_S:.0f} s found in "
                             f"{', '.join(Path(p).name for p in args.runs)}")
    fit = coastdown.fit_runs(veh, runs)
    if args.detect:
        for r, w in zip(fit.runs, fit.weights):
            print(f"segment {r.name}: {3.6 * r.speed_mps.max():.0f} → {3.6 * r.speed_mps.min():.0f} km/h, "
                  f"{r.t_s[-1]:.1f} s, weight in the fit {100 * w:.0f} %")
    plan = coastdown.advise(veh, fit)
    z = coastdown.Z95_1D
    print(f"C_a = {fit.c_a:.4f} ± {fit.sigma_c_a:.4f} (1σ; ±{z * fit.sigma_c_a:.4f} at 95 %)")
    print(f"C_r = {fit.c_r:.5f} ± {fit.sigma_c_r:.5f} (1σ; ±{z * fit.sigma_c_r:.5f} at 95 %)")
    print(f"correlation C_a–C_r {fit.corr:+.3f}; {len(runs)} run(s), speed RMSE {fit.rmse_speed_mps:.4f} m/s, "
          f"fit {fit.fit_ms:.1f} ms")
    if fit.wind_mps is not None:
        print(f"steady wind along the first run's heading: {fit.wind_mps:+.2f} ± {fit.sigma_wind_mps:.2f} m/s "
              "(positive: headwind on the first run)")
    for note in fit.notes:
        print(f"note: {note}")
    print(f"advice: {plan.text}")
    data = coastdown.to_json(fit, plan)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2, allow_nan=False, ensure_ascii=False), encoding="utf-8")
        print(f"wrote {args.json}")
    if args.plot:
        coastdown.plot(fit, args.plot)
        print(f"wrote {args.plot}")
    return 0
