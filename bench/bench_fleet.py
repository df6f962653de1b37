"""`biro fleet` throughput: rides per second with 1 and 2 local workers, and on a real tcp:// cluster.

The rides: a synthetic fleet (biro_fleet.demo; default 4 cars × 8 rides of 3-8 min at 2 Hz with the
default sensor noise), made once. Each configuration analyses all of them from an empty cache (the
cluster is started before the clock runs, so the figure is the analysis, not the start-up):
1. `distributed.LocalCluster`, 1 worker process (1 thread);
2. `distributed.LocalCluster`, 2 worker processes;
3. `dask scheduler --host 127.0.0.1 --port <free>` and two `dask worker tcp://127.0.0.1:<port>` started as
   separate processes (localhost only, no dashboard, stopped at the end whatever happens).
Printed: rides/s of each, the scaling ratio (2 workers / 1 worker; the aim on 2 free cores is ≈ 2),
the CPU seconds per ride and the workers' peak memory: the basis of the 10 000 rides/day estimate in
docs/fleet.md. The machine is shared: the load average is printed beside the figures.

`--full`: then the issue's 30 cars × 20 rides with 6 planted faults on 2 local workers (a few minutes),
printing faults found, start dates off, false flags on the 24 clean cars, and its time.

Run: nice .venv/bin/python bench/bench_fleet.py [--cars 4 --rides 8] [--full]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from bench_model import hour_cycle  # noqa: E402

from biro_core.model import Model  # noqa: E402
from biro_core.sensors import apply_sensor_noise  # noqa: E402
from biro_core.simulate import simulate, telemetry_columns  # noqa: E402
from biro_core.telemetry import telemetry_from_columns, write_telemetry  # noqa: E402
from biro_fleet import demo, engine  # noqa: E402
from biro_fleet.cli import analyse_fleet  # noqa: E402
from biro_fleet.ride_task import analyse_ride  # noqa: E402

DASK = Path(sys.executable).with_name("dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def worker_peak_rss_mb(client) -> float:
    def rss() -> float:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux

    return max(client.run(rss).values())


def measure(name: str, client, paths: list[Path], tmp: Path) -> dict:
    out = tmp / f"out-{name.split()[0]}"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    rows, stats = engine.analyse_rides(client, paths, out, progress=False)
    wall = time.perf_counter() - t0
    cpu = sum(r.get("cpu_s", r["compute_s"]) for r in rows) / len(rows)
    res = {"name": name, "rides": len(rows), "wall_s": wall, "rides_per_s": len(rows) / wall,
           "cpu_s_per_ride": cpu, "peak_rss_mb": worker_peak_rss_mb(client), "failed": stats.failed,
           "workers": stats.workers}
    print(f"{name:<38} {res['rides_per_s']:6.2f} rides/s  ({len(rows)} rides in {wall:5.1f} s, "
          f"{cpu:.2f} CPU s per ride in the task, worker peak {res['peak_rss_mb']:.0f} MB, "
          f"load {os.getloadavg()[0]:.1f})")
    return res


def real_ride_cpu_s(tmp: Path) -> tuple[float, int, float]:
    """CPU seconds of one task on a carsharing-sized ride: the paper route twice (≈ 17 min) at 10 Hz, noisy."""
    car = Model("biro")
    sim = simulate(car, hour_cycle(2))
    cols = apply_sensor_noise(telemetry_columns(sim), np.random.default_rng(5), wheel_radius_m=car.wheel_radius)
    path = tmp / "long" / "ride.csv"
    write_telemetry(path, telemetry_from_columns(cols, {"vehicle": "biro", "vehicle_id": "long"}))
    analyse_ride(path)  # warm: imports and caches, as on a worker that has run a task before
    row = analyse_ride(path)
    return row["cpu_s"], int(sim.t_s.size), row["duration_s"]


def tcp_cluster(port: int) -> list[subprocess.Popen]:
    common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), *common],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    for _ in range(2):
        procs.append(subprocess.Popen(
            [str(DASK), "worker", f"tcp://127.0.0.1:{port}", "--host", "127.0.0.1", "--nthreads", "1",
             "--nworkers", "1", "--memory-limit", "2GiB", *common],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return procs


def stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in reversed(procs):
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cars", type=int, default=4)
    ap.add_argument("--rides", type=int, default=8)
    ap.add_argument("--full", action="store_true", help="also the 30 × 20 fleet with 6 planted faults")
    args = ap.parse_args()
    from distributed import Client

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        plans = demo.plan_fleet(args.cars, args.rides, seed=11)
        t0 = time.perf_counter()
        for p in plans:
            demo.write_car(p, tmp / "rides")
        paths, _ = engine.find_rides([tmp / "rides"])
        print(f"fleet: {len(paths)} rides of {args.cars} cars written in {time.perf_counter() - t0:.1f} s "
              f"(2 Hz, 3-8 min each); {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
        results = []
        for n in (1, 2):
            client = engine.open_client(None, n)
            try:
                client.wait_for_workers(n, timeout=60)
                results.append(measure(f"LocalCluster, {n} worker(s)", client, paths, tmp))
            finally:
                engine.close_client(client)
        port = free_port()
        procs = tcp_cluster(port)
        try:
            client = Client(f"tcp://127.0.0.1:{port}", timeout="60s")
            try:
                client.wait_for_workers(2, timeout=90)
                results.append(measure("tcp:// scheduler + 2 worker processes", client, paths, tmp))
            finally:
                client.close()
        finally:
            stop(procs)
        one, two, tcp = results
        print(f"scaling 1 → 2 local workers: {two['rides_per_s'] / one['rides_per_s']:.2f}× (aim ≈ 2 on 2 free cores); "
              f"tcp:// cluster / local 2 workers: {tcp['rides_per_s'] / two['rides_per_s']:.2f}× (aim ≈ 1)")
        per_ride = min(r["cpu_s_per_ride"] for r in results)
        peak = max(r["peak_rss_mb"] for r in results)
        print(f"the demo's short rides: {per_ride:.2f} CPU s per ride; worker peak {peak:.0f} MB")
        cpu, samples, dur = real_ride_cpu_s(tmp)
        print(f"a carsharing-sized ride ({dur / 60:.0f} min at 10 Hz, {samples} samples): {cpu:.2f} CPU s in the task")
        print(f"10 000 such rides/day: {10_000 * cpu / 3600:.1f} CPU-hours a day = {10_000 * cpu / 86_400:.2f} "
              f"workers busy around the clock, {10_000 * cpu / 7200:.1f} workers to do a day's rides in a 2 h window")
        if args.full:
            t0 = time.perf_counter()
            res = analyse_fleet([], tmp / "full", workers=2, demo_cars=30, demo_rides=20, demo_faults=6,
                                progress=True)
            s = res.scored
            print(f"30 × 20 fleet, 6 planted faults, 2 local workers: {time.perf_counter() - t0:.0f} s in all "
                  f"(analysis {res.stats.seconds:.0f} s, {res.stats.rides_per_s:.2f} rides/s); "
                  f"found {len(s['found'])}/{s['planted']} (rides off: "
                  f"{', '.join(str(f['rides_off']) for f in s['found'])}), named wrong {len(s['wrong_kind'])}, "
                  f"false flags {len(s['false_flags'])} of {s['clean']} clean cars")


if __name__ == "__main__":
    main()
