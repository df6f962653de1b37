"""Latency from a CAN frame entering the graph to the dynamics node's output, at the Biro's real rates.

    .venv/bin/python bench/bench_latency.py [--seconds 60]

`biro launch --replay` plays a simulated ride in real time (rate 1) through the CAN bridge, the
elevation and the dynamics node, each its own process. A probe node here subscribes to
/biro/motor and /biro/energy and stamps every arrival with the wall clock. The dynamics estimate
for bus time t is completed by the motor sample of t + 1 s (the half-window of the acceleration
fit, a fixed, designed delay reported separately); latency = arrival of that estimate − arrival of
the motor message that completed it, i.e. bridge → DDS → dynamics → DDS, everything but the
bridge's own decode (µs per frame, bench/bench_can.py). Reference (issue 3): p99 < 20 ms.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HALF_WINDOW_S = 1.0  # biro_core.ride.SPEED_WINDOW_S / 2


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to measure (wall = ride time)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="biro-latency-"))
    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 80)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_LOG_DIR"] = str(tmp / "roslog")
    log = tmp / "ride.log"
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", "simulate", "--cycle", "paper-route", "--csv",
                        str(tmp / "ride.csv"), "--can", str(log)], capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"biro simulate failed: {r.stderr.strip()}")

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_interfaces.msg import EnergyEstimate, MotorState

    ctx = Context()
    rclpy.init(context=ctx)
    probe = Node("latency_probe", context=ctx)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    motor: dict[int, float] = {}
    energy: list[tuple[float, float]] = []

    def key(stamp) -> int:
        return int(round((stamp.sec + 1e-9 * stamp.nanosec) * 50.0))  # 20 ms motor grid

    probe.create_subscription(MotorState, "/biro/motor", lambda m: motor.setdefault(key(m.header.stamp),
                                                                                   time.perf_counter()), qos)
    probe.create_subscription(EnergyEstimate, "/biro/energy", lambda m: energy.append(
        (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, time.perf_counter())), qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    graph = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", "1"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t_end = time.monotonic() + 40.0 + args.seconds
    while time.monotonic() < t_end and graph.poll() is None:
        time.sleep(0.5)
        if len(energy) > 10 * args.seconds:
            break
    graph.send_signal(2)
    try:
        graph.wait(timeout=30)
    except subprocess.TimeoutExpired:
        graph.kill()
    stop.set()
    spinner.join()
    ex.shutdown()
    probe.destroy_node()
    ctx.try_shutdown()

    lat = []
    t_first = min(energy)[0] if energy else 0.0
    for t_e, arrival in energy:
        if t_e < t_first + 2 * HALF_WINDOW_S:
            continue  # the first window's estimates all come out together when it completes
        m = motor.get(int(round((t_e + HALF_WINDOW_S) * 50.0)))
        if m is not None:
            lat.append(1000.0 * (arrival - m))
    if len(lat) < 20:
        print(f"too few matched estimates ({len(lat)} of {len(energy)}): the graph did not run")
        return 1
    lat = np.array(lat)
    med, p99 = float(np.median(lat)), float(np.percentile(lat, 99))
    print(f"CAN frame -> /biro/energy, {lat.size} estimates at real time ({len(motor)} motor messages):")
    print(f"  designed delay (half window of the acceleration fit): {1000 * HALF_WINDOW_S:.0f} ms, not counted")
    print(f"  processing latency median {med:.1f} ms, p99 {p99:.1f} ms; reference p99 < 20 ms: ratio {p99 / 20:.2f}")
    print(f"  load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
