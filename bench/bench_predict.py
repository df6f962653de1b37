"""How long one prediction before the ride and one online update take (issue 11: ≤ 50 ms and ≤ 2 ms).

    .venv/bin/python bench/bench_predict.py [--km 16]

A virtual i3 history (8 rides, tests/predict/virtual.py) trains the predictor once (not timed: it is done
when the history changes, not per prediction); then, on a route of --km km:
- `Predictor.plan` (the hybrid: speed model, 5 planned drives through the physics, loads, interval),
  beside the physics-only path (`Predictor.fit([]).plan`, the same planning without learned parts) and
  one bare `Model.evaluate` of the planned drive;
- one online update (`OnlineRefiner.update_power`, a 15 s window: the Kalman step) and one `estimate`
  (the rest re-predicted from the plan's tables), beside one physics evaluation of a 15 s window.
Each figure is the median of repeated runs, printed with its goal and the ratio figure / goal.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "predict"))

from virtual import model, route_of, virtual_ride  # noqa: E402

from biro_core.predict import OnlineRefiner, Predictor, history_ride  # noqa: E402
from biro_core.predict.hybrid import drive_inputs, physics_power  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    fn()  # warm caches (imports, sklearn's first call)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--km", type=float, default=16.0)
    args = ap.parse_args()
    m = model()
    hist = [history_ride(virtual_ride(s, length_m=4000.0 + 600.0 * s), m) for s in range(8)]
    hybrid = Predictor(m).fit(hist)
    physics_only = Predictor(m).fit([])
    route = route_of(args.km * 1000.0)
    plan = hybrid.plan(route)
    inputs = drive_inputs(plan.drive, route, 80.0)
    window = inputs.subset(inputs.t_s < 15.0)
    refiner = OnlineRefiner(hybrid, plan)

    def update() -> None:
        refiner.update_power(120.0, 3000.0)

    rows = [
        ("prediction before the ride (hybrid plan)", median_ms(lambda: hybrid.plan(route), 15), 50.0),
        ("  physics-only plan (no history)", median_ms(lambda: physics_only.plan(route), 15), 50.0),
        ("  one Model.evaluate of the planned drive", median_ms(lambda: m.evaluate(inputs), 15), 50.0),
        ("online update (one Kalman step, 15 s window)", median_ms(update, 200), 2.0),
        ("  online estimate (rest from the plan's tables)",
         median_ms(lambda: refiner.estimate(300.0, 4000.0, 1.5e6), 200), 2.0),
        ("  physics of the 15 s window (physics_power)", median_ms(lambda: physics_power(m, window), 200), 2.0),
    ]
    print(f"route {args.km:.0f} km, planned drive {plan.drive.t_s.size} s at 1 Hz, history {len(hist)} virtual rides")
    print(f"{'what':52s} {'ms':>8s} {'goal':>6s} {'ratio':>6s}")
    for name, ms, goal in rows:
        print(f"{name:52s} {ms:8.2f} {goal:6.1f} {ms / goal:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
