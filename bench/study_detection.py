"""How reliable is `biro diagnose`? False-positive rate on clean rides and the smallest hidden effects found.

    .venv/bin/python bench/study_detection.py [--rides 30] [--seeds 3]

Clean rides: paper-route, ece15, wltc1 and a hilly user cycle, with varied seeds, sensor noise on or
off, crew mass, ambient temperature and start SOC; a false positive is any significant candidate.
Detection limit: on the paper route (out and back), per magnitude, over several noise seeds, the
effect counts as found when it is the top significant candidate with its parameter within ±25 %.
Prints both tables and the figures that docs and closing notes quote.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "diagnose"))

from conftest import hilly_cycle  # noqa: E402

from biro_core.commands.diagnose import build_model  # noqa: E402
from biro_core.commands.simulate import simulated_ride  # noqa: E402
from biro_core.diagnose import diagnose  # noqa: E402
from biro_core.ride import prepare_ride  # noqa: E402


def run_one(cycle: str, effects=(), **kw):
    tel, _sim, _m = simulated_ride(cycle, list(effects), **kw)
    model, _ = build_model("biro", [], [])
    return diagnose(prepare_ride(tel, model.profile), model)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rides", type=int, default=30)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="biro-study-"))
    t0 = time.perf_counter()
    cycles = ["paper-route", "ece15", "hilly", "paper-route", "ece15", "wltc1"]
    fp, n = [], 0
    for k in range(args.rides):
        cycle = cycles[k % len(cycles)]
        spec = str(hilly_cycle(tmp / f"h{k}.csv", seed=k)) if cycle == "hilly" else cycle
        kw = dict(
            seed=100 + k,
            noise=k % 4 != 3,
            crew_mass_kg=80.0 + 40.0 * (k % 3),
            ambient_temp_c=2.0 + 4.0 * (k % 6),
            soc0_pct=55.0 + 7.0 * (k % 5),
        )
        d = run_one(spec, **kw)
        n += 1
        sig = [c.effect for c in d.candidates if c.significant]
        if sig:
            fp.append((cycle, kw, sig))
        print(
            f"clean ride {k + 1:2d}/{args.rides} {cycle:<12} RMSE {d.rmse_power_w:6.1f} W, energy error "
            f"{d.energy_error_pct:+5.2f} %, significant: {', '.join(sig) or 'none'}",
            flush=True,
        )
    print(f"\nfalse positives: {len(fp)} of {n} clean rides ({100 * len(fp) / n:.1f} %)")
    for f in fp:
        print("  ", f)

    sweeps = {
        "aux_load": ("power_w", [2, 5, 10, 20, 50]),
        "wind": ("speed_mps", [0.3, 0.5, 1.0, 2.0, 4.0]),
        "extra_mass": ("mass_kg", [1, 2, 5, 10, 40]),
    }
    print("\ndetection on the paper route (found = top significant, parameter within ±25 %):")
    limits = {}
    for effect, (param, values) in sweeps.items():
        for v in values:
            spec = f"{effect}:{param}={v}" + (",from_deg=60" if effect == "wind" else "")
            found = 0
            for s in range(args.seeds):
                d = run_one("paper-route", [spec], seed=200 + s)
                sig = [c for c in d.candidates if c.significant]
                if sig and sig[0].effect == effect and abs(sig[0].params[param] - v) <= 0.25 * v:
                    found += 1
            print(f"  {effect:<11} {param}={v:<6} found in {found}/{args.seeds}", flush=True)
            if found == args.seeds and effect not in limits:
                limits[effect] = (param, v)
            elif found < args.seeds:
                limits.pop(effect, None)  # the smallest from which on every larger one is found too
    print("\nsmallest magnitude found in every seed: " + ", ".join(f"{e} {p}={v}" for e, (p, v) in limits.items()))
    print(f"study time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
