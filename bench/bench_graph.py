"""Graph throughput: replay a candump log through the launched graph (`biro launch --replay
--record`) at rising rates; report the highest rate that is sustained (the replay takes
duration/rate) with nothing lost (every /biro/motor message in the bag), and CPU per node at
real-time rate (psutil, % of one core).

    .venv/bin/python bench/bench_graph.py [--rates 10,20,40] [--cpu-seconds 20] [--log LOG]

References (issue 3): >= 20x replay, < 5 % of a core per node at 1x. Prints figure, reference,
ratio. Uses its own ROS_DOMAIN_ID (150..229), LOCALHOST discovery and a temp ROS_LOG_DIR.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from biro_bringup.bagio import read_messages  # noqa: E402


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 80)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_LOG_DIR"] = str(tmp / "roslog")
    return env


def _make_log(tmp: Path) -> tuple[Path, float]:
    """A simulated ECE-15 (195 s) as candump log; returns (log, ride duration s)."""
    log = tmp / "ece15.log"
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", "simulate", "--cycle", "ece15", "--noise", "none",
                        "--csv", str(tmp / "ece15.csv"), "--can", str(log)], capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"biro simulate failed: {r.stderr.strip()}")
    return log, _log_duration(log)


def _log_duration(log: Path) -> float:
    import gzip

    opener = gzip.open if log.suffix == ".gz" else open
    first = last = None
    with opener(log, "rt") as f:
        for line in f:
            m = re.match(r"\((\d+\.\d+)\)", line)
            if m:
                t = float(m.group(1))
                first = t if first is None else first
                last = t
    return (last or 0.0) - (first or 0.0)


EXTRA: list[str] = []  # e.g. ["--graph", FILE]


def _launch(log: Path, rate: float, rec: Path, env: dict[str, str], extra: list[str] = EXTRA) -> dict:
    """Run one replay; times of the launcher's own progress lines (monotonic)."""
    cmd = [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", f"{rate:g}",
           "--record", str(rec), *extra]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    marks: dict[str, float] = {}
    lines: list[str] = []
    for line in p.stdout:
        lines.append(line)
        now = time.monotonic() - t0
        if "started can_bridge" in line:
            marks["source_start"] = now
        elif "finished the replay" in line:
            marks["source_end"] = now
    p.wait()
    marks["code"] = p.returncode
    marks["total"] = time.monotonic() - t0
    marks["tail"] = "".join(lines[-15:])
    return marks


def _count_motor(rec: Path) -> int:
    return sum(1 for bag in rec.glob("ride_*") for _ in read_messages(bag, topics=["/biro/motor"]))


def bench_rates(log: Path, duration: float, rates: list[float], tmp: Path, env: dict[str, str]) -> float:
    # can_bridge: start_delay_s 3 s (launcher), end_delay_s 0.5 s (its own file): not replay time.
    overhead = 3.0 + 0.5
    best = 0.0
    reference = None
    print(f"ride {duration:.1f} s; replay through the launched graph (bridge start/end delays {overhead:g} s excluded)")
    print(f"{'rate':>6} {'replay s':>9} {'achieved':>9} {'motor msgs':>11} {'complete':>9}")
    for rate in rates:
        rec = tmp / f"rec_{rate:g}"
        m = _launch(log, rate, rec, env)
        if m["code"] != 0 or "source_start" not in m or "source_end" not in m:
            print(f"{rate:>6g}  launch failed (exit {m['code']}):\n{m['tail']}")
            break
        replay = m["source_end"] - m["source_start"] - overhead
        achieved = duration / replay if replay > 0 else float("inf")
        n = _count_motor(rec)
        reference = reference or round(duration * 50)  # 50 Hz /biro/motor over the ride
        complete = n >= reference - 1
        print(f"{rate:>6g} {replay:>9.2f} {achieved:>8.1f}x {n:>11d} {str(complete):>9}")
        if complete and achieved >= 0.9 * rate:
            best = rate
        else:
            break
    print(f"highest sustained replay rate: {best:g}x   reference >= 20x   ratio {best / 20:.2f}")
    return best


def bench_cpu(log: Path, seconds: float, tmp: Path, env: dict[str, str], rate: float = 1.0) -> None:
    """CPU per node while replaying at `rate` (1 = real time), sampled after the start-up."""
    rec = tmp / f"rec_cpu_{rate:g}"
    cmd = [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", f"{rate:g}", "--record",
           str(rec),
           *EXTRA]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    started = threading.Event()

    def _read() -> None:
        for line in p.stdout:
            if "started can_bridge" in line:
                started.set()

    threading.Thread(target=_read, daemon=True).start()
    try:
        if not started.wait(60):
            print("CPU: the bridge did not start within 60 s")
            return
        time.sleep(5.0)  # bridge start delay + imports
        launcher = psutil.Process(p.pid)
        procs = {c.pid: c for c in launcher.children(recursive=False)}
        names = {}
        for pid, c in procs.items():
            cmdline = c.cmdline()
            names[pid] = next((a.split("=", 1)[1] for a in cmdline if a.startswith("__node:=")), cmdline[2:3])
        before = {pid: sum(c.cpu_times()[:2]) for pid, c in procs.items()}
        before[p.pid] = sum(launcher.cpu_times()[:2])
        t0 = time.monotonic()
        time.sleep(seconds)
        dt = time.monotonic() - t0
        ref = 5.0 * rate
        print(f"CPU per node at {rate:g}x over {dt:.0f} s (% of one core; reference < {ref:g} %):")
        worst = 0.0
        for pid, c in list(procs.items()) + [(p.pid, launcher)]:
            try:
                used = sum(c.cpu_times()[:2]) - before[pid]
            except psutil.NoSuchProcess:
                continue
            pct = 100 * used / dt
            name = names.get(pid, "launcher")
            worst = max(worst, pct) if name != "launcher" else worst
            print(f"  {name:<12} {pct:6.2f} %   ratio {pct / ref:.2f}")
        print(f"worst node: {worst:.2f} %   reference < {ref:g} %   ratio {worst / ref:.2f}")
    finally:
        p.send_signal(2)
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="10,20,40", help="comma-separated replay rates to try, rising")
    ap.add_argument("--cpu-seconds", type=float, default=20.0, help="CPU sampling window at 1x (0: skip)")
    ap.add_argument("--log", type=Path, help="candump log to replay (default: a simulated ECE-15)")
    ap.add_argument("--cpu-rate", type=float, default=1.0, help="replay rate of the CPU sampling (1 = real time)")
    ap.add_argument("--graph", type=Path, help="launch YAML (default: the project's graph)")
    args = ap.parse_args()
    if args.graph:
        EXTRA.extend(["--graph", str(args.graph)])
    with tempfile.TemporaryDirectory(prefix="biro-bench-graph-") as d:
        tmp = Path(d)
        env = _env(tmp)
        if args.log:
            log, duration = args.log, _log_duration(args.log)
        else:
            log, duration = _make_log(tmp)
        bench_rates(log, duration, [float(r) for r in args.rates.split(",")], tmp, env)
        if args.cpu_seconds > 0:
            bench_cpu(log, args.cpu_seconds, tmp, env, rate=args.cpu_rate)
    return 0


if __name__ == "__main__":
    sys.exit(main())
