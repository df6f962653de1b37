"""Why a restarted node got no data (issue 13's kill -9 flake), reproduced without the graph.

One reliable writer at 150 Hz with a deep history (the bridge's `queue_depth: 5000`), one reader that stays,
and one reader killed with SIGKILL and started again N times. Printed: the time from the restarted reader's
subscription to its first sample, against the reader that joined fresh (the first start). With Fast DDS's
default 3 s heartbeat a restarted reader waited up to 14 s or more (docs/reliability.md); `--heartbeat 0.1`
gives the writers the profile `biro launch` gives its nodes (biro_bringup.launcher.write_dds_profile).

    .venv/bin/python bench/dds_restart_repro.py [--restarts 12] [--writer-depth 5000] [--heartbeat 0|0.1]
                                                [--subscribe-delay 0]

Traffic stays on this machine: LOCALHOST discovery and its own ROS domain (the tests' lock).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 150.0


def writer(depth: int) -> None:
    """Publish /biro/motor at RATE_HZ, reliable, KEEP_LAST depth, until killed."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_interfaces.msg import MotorState

    rclpy.init(args=[])
    node = rclpy.create_node("repro_writer")
    pub = node.create_publisher(MotorState, "/biro/motor",
                                QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    t0, i = time.monotonic(), 0
    while True:
        msg = MotorState()
        msg.vehicle_speed_mps = float(i)
        pub.publish(msg)
        i += 1
        time.sleep(max(0.0, t0 + i / RATE_HZ - time.monotonic()))


def reader(name: str, delay_s: float) -> None:
    """Subscribe after delay_s and print 'first S' (seconds from subscribing to the first sample)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_interfaces.msg import MotorState

    rclpy.init(args=[])
    node = rclpy.create_node(name)
    time.sleep(delay_s)
    t_sub = time.monotonic()
    seen: list[float] = []

    def on_motor(_msg: MotorState) -> None:
        if not seen:
            seen.append(time.monotonic() - t_sub)
            print(f"first {seen[0]:.3f}", flush=True)

    node.create_subscription(MotorState, "/biro/motor", on_motor,
                             QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))
    ex = EventsExecutor()
    ex.add_node(node)
    while True:
        ex.spin_once(timeout_sec=0.1)


def first_sample_s(proc: subprocess.Popen, limit_s: float) -> float:
    """The reader's 'first S' line, or NaN when none came within limit_s."""
    deadline = time.monotonic() + limit_s
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([proc.stdout], [], [], left)
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("first "):
            return float(line.split()[1])
    return math.nan


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", choices=["harness", "writer", "reader"], default="harness", help=argparse.SUPPRESS)
    ap.add_argument("--name", default="repro_reader", help=argparse.SUPPRESS)
    ap.add_argument("--restarts", type=int, default=12)
    ap.add_argument("--writer-depth", type=int, default=5000)
    ap.add_argument("--heartbeat", type=float, default=0.0,
                    help="writers' heartbeat period, s (0 = Fast DDS default, 3 s)")
    ap.add_argument("--subscribe-delay", type=float, default=0.0,
                    help="s between a reader's start and its subscription")
    ap.add_argument("--limit", type=float, default=20.0, help="s to wait for a restarted reader's first sample")
    args = ap.parse_args()
    if args.role == "writer":
        writer(args.writer_depth)
        return 0
    if args.role == "reader":
        reader(args.name, args.subscribe_delay)
        return 0

    sys.path.insert(0, str(ROOT / "tests"))
    import conftest  # noqa: F401  - LOCALHOST discovery, a ROS domain from the tests' lock

    from biro_bringup.launcher import FASTDDS_PROFILE_ENV, GraphConfig, write_dds_profile

    env = dict(os.environ)
    tmp = Path(tempfile.mkdtemp(prefix="biro-dds-repro-"))
    if args.heartbeat > 0:
        env[FASTDDS_PROFILE_ENV] = str(write_dds_profile(GraphConfig(nodes=[], heartbeat_period_s=args.heartbeat), tmp))
    me = [sys.executable, str(Path(__file__).resolve())]

    def start(role: str, name: str = "repro_reader", delay: float = 0.0) -> subprocess.Popen:
        return subprocess.Popen(me + ["--role", role, "--name", name, "--writer-depth", str(args.writer_depth),
                                      "--subscribe-delay", str(delay)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)

    procs = [start("writer"), start("reader", "repro_steady")]
    try:
        victim = start("reader", "repro_victim", args.subscribe_delay)
        fresh = first_sample_s(victim, args.limit)
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; writer depth {args.writer_depth}, "
              f"heartbeat {f'{args.heartbeat:g} s' if args.heartbeat > 0 else 'Fast DDS default (3 s)'}")
        print(f"fresh reader: first sample {fresh:.2f} s after subscribing")
        times = []
        for i in range(args.restarts):
            time.sleep(2.0)
            victim.send_signal(signal.SIGKILL)
            victim.wait()
            time.sleep(0.5)
            victim = start("reader", "repro_victim", args.subscribe_delay)
            times.append(first_sample_s(victim, args.limit))
            print(f"restart {i + 1}: first sample {times[-1]:.2f} s after subscribing", flush=True)
        victim.kill()
    finally:
        for p in procs:
            p.kill()
    got = [t for t in times if math.isfinite(t)]
    summary = f"restarted readers: {len(got)} of {len(times)} got data within {args.limit:g} s"
    if got:
        summary += f"; median {statistics.median(got):.2f} s, max {max(got):.2f} s (a fresh reader: {fresh:.2f} s)"
    print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
