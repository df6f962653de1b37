"""CPU time per node, two source trees alternately (issue 15 must-show: no CPU regression per node).

Each run: `biro launch --replay LOG --rate R --record DIR` with PYTHONPATH=<tree>/src (so the nodes,
launcher and configs are that tree's), the same candump log for both. CPU = user+system seconds of
each node's process (psutil, /proc) from the first /biro/motor message seen to ride_s/rate wall
seconds later, divided by those wall seconds (% of one core). Load average printed per run.

    .venv/bin/python bench/bench_cpu_trees.py --trees old=/tmp/old-worktree new=. --pairs 3 --ride 60 --rate 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MODULES = {"can_bridge": "biro_can_bridge.node", "elevation": "biro_elevation.node",
           "dynamics": "biro_dynamics.node", "recorder": "biro_bringup.recorder", "mpc": "biro_mpc.node",
           "predictor": "biro_predictor.node"}


def node_pids(launcher: int) -> dict[str, int]:
    import psutil

    out = {}
    for c in psutil.Process(launcher).children():
        try:
            cmd = " " + " ".join(c.cmdline()) + " "
        except psutil.Error:
            continue
        for node, mod in MODULES.items():
            if f" -m {mod} " in cmd:
                out[node] = c.pid
    return out


class FirstMotor:
    """Monotonic time of the first /biro/motor message (raw: no decoding, any tree's type)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.node import Node

        from biro_interfaces.msg import MotorState

        rclpy.init()
        self.node = Node("cpu_compare_probe")
        self.t: float | None = None
        self.node.create_subscription(MotorState, "/biro/motor", self._on, 10, raw=True)
        self.stop = False
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _on(self, _data: bytes) -> None:
        if self.t is None:
            self.t = time.monotonic()

    def _spin(self) -> None:
        import rclpy

        while not self.stop:
            rclpy.spin_once(self.node, timeout_sec=0.1)

    def reset(self) -> None:
        self.t = None


def run(tree: Path, log: Path, rate: float, ride_s: float, work: Path, probe: FirstMotor,
        route: Path | None) -> dict:
    import psutil

    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    probe.reset()
    cmd = [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", str(rate),
           "--record", str(work / f"bags_{time.time_ns()}")]
    if route:
        cmd += ["--route", str(route)]
    load0 = os.getloadavg()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=str(tree))
    procs: dict[str, psutil.Process] = {}
    first: dict[str, tuple[float, float]] = {}
    last: dict[str, tuple[float, float]] = {}
    whole: dict[str, float] = {}
    wall = ride_s / rate
    try:
        while proc.poll() is None:
            time.sleep(0.25)
            for node, pid in node_pids(proc.pid).items():
                if node not in procs:
                    procs[node] = psutil.Process(pid)
            if probe.t is None:
                continue
            now = time.monotonic()
            for node, p in procs.items():
                try:
                    ct = p.cpu_times()
                except psutil.Error:
                    continue
                first.setdefault(node, (now, ct.user + ct.system))
                whole[node] = ct.user + ct.system  # to the node's exit: the whole ride's work, lag or not
                if now - probe.t <= wall - 0.5:  # the end of the ride: drain and shutdown are not the steady load
                    last[node] = (now, ct.user + ct.system)
    finally:
        if proc.poll() is None:
            proc.wait(timeout=120)
    load1 = os.getloadavg()
    cpu = {n: 100.0 * (last[n][1] - first[n][1]) / max(last[n][0] - first[n][0], 1e-9)
           for n in last if last[n][0] > first[n][0]}
    cpu_s = {n: whole[n] - first[n][1] for n in whole}  # CPU seconds from the first frame to the end
    return {"tree": str(tree), "rc": proc.returncode, "cpu_pct": cpu, "cpu_s_ride": cpu_s,
            "load_before": load0[0], "load_after": load1[0],
            "load5_before": load0[1]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trees", nargs="+", required=True, help="label=path")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--ride", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--route", type=Path, default=None)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT / "bench"))
    import conftest  # noqa: F401 - own ROS domain (flock), LOCALHOST, temp log dir
    import fault_table

    trees = [t.split("=", 1) for t in args.trees]
    results = []
    with tempfile.TemporaryDirectory(prefix="h3-cpu-") as tmp:
        log = fault_table.make_ride_log(Path(tmp), args.ride)
        probe = FirstMotor()
        for i in range(args.pairs):
            order = trees if i % 2 == 0 else trees[::-1]  # alternate which goes first
            for label, path in order:
                r = run(Path(path), log, args.rate, args.ride, Path(tmp), probe, args.route)
                r["label"], r["pair"] = label, i
                results.append(r)
                print(json.dumps(r), flush=True)
                args.out.write_text(json.dumps(results, indent=1))
        probe.stop = True
    return 0


if __name__ == "__main__":
    sys.exit(main())
