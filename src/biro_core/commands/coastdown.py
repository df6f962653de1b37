"""`biro coastdown RUN... [--profile P] [--json OUT.json] [--plot OUT.png]` (contract §9).

C_a and C_r fitted jointly over coast-down runs (`biro_core.coastdown`), with σ, their correlation
and the runs still to drive for C_a to ±0.02 at 95 %."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from biro_core import coastdown
from biro_core.profile import load_profile
from biro_core.ride import load_ride


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="coast-down runs: telemetry CSVs, bags or candump logs")
    parser.add_argument("--profile", default="biro", help="vehicle profile (bundled name or YAML; default biro)")
    parser.add_argument("--json", metavar="OUT.json", help="write the result as JSON (contract §9)")
    parser.add_argument("--plot", metavar="OUT.png", help="speed measured and fitted, residuals, 95 %% ellipse")


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    veh = coastdown.vehicle_of(profile)
    runs = []
    for path in args.runs:
        name = Path(path).name
        runs.append(coastdown.run_from_ride(load_ride(path), profile, name, veh))
        r = runs[-1]
        print(f"read {path}: {r.t_s[-1]:.1f} s, {3.6 * r.speed_mps[0]:.0f} → {3.6 * r.speed_mps[-1]:.0f} km/h"
              + (f"; {r.note}" if r.note else ""), file=sys.stderr)
    fit = coastdown.fit_runs(veh, runs)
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
