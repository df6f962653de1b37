"""Diagnosing a 1 h ride at 10 Hz, and writing its HTML report.

The ride: the paper route driven 7× back to back (≈ 59 min, 35,000 samples at 10 Hz) by the
virtual car with a hidden 150 W auxiliary load and the default sensor noise, written as
telemetry CSV. Timed: reading + preparing + `diagnose` (all candidates ranked), aim < 10 s; then
`write_report`, aim ≈ 2 s and < 2 MB. CPU time of this process is the figure (the machine is
shared; wall time is printed beside it).

Run on one core: taskset -c 0 .venv/bin/python bench/bench_diagnose.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from bench_model import hour_cycle, report  # noqa: E402

from biro_core.diagnose import diagnose  # noqa: E402
from biro_core.model import Model  # noqa: E402
from biro_core.report import write_report  # noqa: E402
from biro_core.ride import load_ride, prepare_ride  # noqa: E402
from biro_core.sensors import apply_sensor_noise  # noqa: E402
from biro_core.simulate import simulate, telemetry_columns  # noqa: E402
from biro_core.telemetry import telemetry_from_columns, write_telemetry  # noqa: E402


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - t0, time.process_time() - c0)


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        car = Model("biro").with_effect("aux_load", {"power_w": 150.0})
        sim = simulate(car, hour_cycle())
        cols = apply_sensor_noise(telemetry_columns(sim), np.random.default_rng(1), wheel_radius_m=car.wheel_radius)
        tel = telemetry_from_columns(cols, {"vehicle": "biro", "crew_mass_kg": "80"})
        csv = tmp / "hour.csv"
        write_telemetry(csv, tel)
        print(f"ride: {len(tel)} samples, {tel.columns['t_s'][-1] / 60:.1f} min, hidden aux_load 150 W, noise default")

        def run():
            ride_tel = load_ride(csv)
            model = Model("biro")
            return diagnose(prepare_ride(ride_tel, model.profile), model)

        diag, fig = timed(run)
        report("read + prepare + diagnose (1 h, 10 Hz)", fig, 10.0, "aim")
        best = next((c for c in diag.candidates if c.significant), None)
        print(
            f"  energy error {diag.energy_error_pct:+.1f} %, RMSE {diag.rmse_power_w:.1f} W; top significant: "
            + (f"{best.effect} {best.params}" if best else "none")
        )
        out = tmp / "hour.html"
        _none, fig = timed(lambda: write_report(diag, out))
        report("write_report (1 h, 10 Hz)", fig, 2.0, "aim ~2 s")
        size = out.stat().st_size
        print(f"{'report size':<38} {size / 1e6:8.2f} MB   reference 2.00 MB (limit)   ratio {size / 2e6:5.2f}")


if __name__ == "__main__":
    main()
