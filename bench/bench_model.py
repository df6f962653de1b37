"""Model evaluation and forward-simulation speed on a 1 h ride at 10 Hz (≈ 35,500 samples).

(a) `Model.evaluate` and `biro_core.diagnose.terminal_power` along a given 1 h speed trace
    (the paper route driven 7× back to back, 10 Hz): aim ≤ 50 ms each.
(b) the forward simulation with the PID driver (`biro_core.simulate.simulate`) of the same 1 h
    trace: aim ≤ 1 s; reference NREL FASTSim 3.1 ≈ 0.6 s for such a trace on these machines,
    timed here in a separate venv when it can be installed and run offline (see `fastsim_time`).

Run on one core: taskset -c 0 .venv/bin/python bench/bench_model.py
Each figure is printed with its reference and the ratio figure / reference (< 1 = faster).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from biro_core.cycles import Cycle, load_cycle
from biro_core.model import default_model
from biro_core.route import Route

REPEATS = 7  # 7 × 506 s of the paper route ≈ 59 min


def hour_cycle(repeats: int = REPEATS) -> Cycle:
    """The paper route driven `repeats` times back to back (≈ 1 h): its target speed and its road
    (elevation, heading, position) laid end to end, so every lap has the route's real slopes."""
    one = load_cycle("paper-route")
    r = one.route
    period = float(one.t_s[-1] + 1.0)
    lap = float(r.distance_m[-1]) + 0.1  # each lap starts 0.1 m after the last one ended
    t = np.concatenate([one.t_s + k * period for k in range(repeats)])
    v = np.tile(one.speed_mps, repeats)
    route = Route(
        np.concatenate([r.distance_m + k * lap for k in range(repeats)]),
        np.tile(r.elevation_m, repeats),
        np.tile(r.heading_rad, repeats),
        np.tile(r.lat_deg, repeats),
        np.tile(r.lon_deg, repeats),
        name=f"paper-route x{repeats}",
    )
    return Cycle(f"paper-route x{repeats}", t, v, route)


def best_of(fn, n: int = 5) -> tuple[float, float]:
    """Best (wall, CPU) seconds over n runs. On this shared 2-core machine the wall time includes
    waiting for other people's processes; the CPU time of this process is the fair figure."""
    wall = cpu = float("inf")
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def hour_inputs():
    """The 1 h trace as model inputs at 10 Hz (RideInputs, from one drive of it) and as a Cycle."""
    from biro_core.simulate import simulate

    cycle = hour_cycle()
    sim = simulate(default_model(), cycle, dt=0.1)
    return sim.inputs, cycle


def fastsim_time(tmp: Path, t_s: np.ndarray, v_mps: np.ndarray) -> tuple[float | None, str]:
    """Time NREL FASTSim 3.1 on the same speed trace, in a separate venv (never the project's).

    Returns (seconds or None, what happened). FASTSim is installed with pip into
    $FASTSIM_VENV (default /tmp/fastsim-venv) beforehand; this only runs it, offline."""
    import json
    import subprocess

    venv = Path(os.environ.get("FASTSIM_VENV", "/tmp/fastsim-venv"))
    py = venv / "bin" / "python"
    if not py.exists():
        return None, f"no FASTSim venv at {venv} (python3 -m venv {venv} && {venv}/bin/pip install 'fastsim==3.1.*')"
    trace = tmp / "trace.json"
    trace.write_text(json.dumps({"t": t_s.tolist(), "v": v_mps.tolist()}))
    script = tmp / "run_fastsim.py"
    script.write_text(FASTSIM_SCRIPT)
    try:
        res = subprocess.run([str(py), str(script), str(trace)], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return None, "FASTSim did not finish within 120 s"
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["no output"])[-1]
        return None, f"FASTSim failed to run here: {last}"
    return float(res.stdout.strip().splitlines()[-1]), "FASTSim 3.1 timed in its own venv"


FASTSIM_SCRIPT = r"""
import json, sys, time
import fastsim as fsim
d = json.load(open(sys.argv[1]))
veh = fsim.Vehicle.from_resource("2022_Renault_Zoe_ZE50_R135.yaml")
cyc = fsim.Cycle.from_pydict({"time_seconds": d["t"], "speed_meters_per_second": d["v"]})
best = float("inf")
for _ in range(3):
    sd = fsim.SimDrive(veh, cyc)
    t0 = time.process_time()  # CPU time, as the project's own figures
    sd.walk()
    best = min(best, time.process_time() - t0)
print(best)
"""


def main() -> None:
    import tempfile

    from biro_core.residuals import terminal_power
    from biro_core.simulate import simulate

    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    print(
        f"cores available to this process: {sorted(cores) if cores else 'unknown'}"
        + ("" if cores and len(cores) == 1 else "  (run under `taskset -c 0` for one core)")
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        inputs, cycle = hour_inputs()
        n = len(inputs)
        model = default_model()
        print(f"trace: paper route × {REPEATS}, {inputs.t_s[-1] / 60:.1f} min at 10 Hz, {n} samples")
        t_eval = best_of(lambda: model.evaluate(inputs))
        t_term = best_of(lambda: terminal_power(model, inputs))
        report("Model.evaluate (1 h, 10 Hz)", t_eval, 0.050, "aim")
        report("diagnose.terminal_power (1 h, 10 Hz)", t_term, 0.050, "aim")
        t_sim = best_of(lambda: simulate(model, cycle, dt=0.1), n=3)
        report("simulate, PID driver (1 h, 10 Hz)", t_sim, 1.0, "aim")
        fs, why = fastsim_time(tmp, inputs.t_s, inputs.speed)
        if fs is None:
            print(f"FASTSim: {why}; using the stated reference 0.6 s")
            report("simulate vs FASTSim 3.1 (stated)", t_sim, 0.6, "FASTSim 3.1, stated figure")
        else:
            print(f"FASTSim 3.1 on the same trace, this run: {fs:.3f} s ({why})")
            report("simulate vs FASTSim 3.1 (measured)", t_sim, fs, "FASTSim 3.1, same trace, same run")


def report(what: str, figure: tuple[float, float], ref_s: float, ref_name: str) -> None:
    wall, cpu = figure
    print(
        f"{what:<38} CPU {1000 * cpu:8.1f} ms (wall {1000 * wall:8.1f})   reference {1000 * ref_s:6.1f} ms"
        f" ({ref_name})   ratio {cpu / ref_s:5.2f}"
    )


if __name__ == "__main__":
    main()
