"""The mpc node as its own process (`python -m biro_mpc.node`, as `biro launch` starts it) on the sample ride's
route: its CPU at 1x (from /proc, the node process only), and in a replay at 10x the advice rate in bus time
and the p99 of its compute time (the Advice messages' solve_ms), each beside its aim.

The feeder (this process) plays the sample ride's speed as /biro/motor at 50 Hz of bus time, a SOC on
/biro/battery at 50 Hz (the CAN bridge's rate; `--battery-hz`) and the bus time on /clock (the node on
use_sim_time), as the CAN bridge does in a replay, at 1x and 10x real time. The node's CPU is split by thread
(the Python thread that runs the callbacks, the middleware's).

    .venv/bin/python bench/bench_mpc_node.py [--seconds-1x 40] [--seconds-10x 30] [--route bags/sample_route.csv]

Add --profile OUT.svg (a flame graph) or OUT.txt (collapsed stacks) to record the node with py-spy during
the 1x run (py-spy is no project dependency: `.venv/bin/pip install py-spy`).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CPU_AIM_PCT = 10.0
RATE_AIM_HZ = 5.0
P99_AIM_MS = 200.0  # the advice period at 5 Hz: a compute time beyond it would delay the next advice


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds per thread of a process, keyed "name/tid" (where a process's CPU goes: the Python thread that
    runs the callbacks, or the middleware's own threads)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat.split("(", 1)[1].rsplit(")", 1)[0]
        fields = stat.rsplit(")", 1)[1].split()
        out[f"{name}/{task.name}"] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def line(what: str, value: float, unit: str, aim: float, note: str, higher_is_better: bool = False) -> None:
    ratio = value / aim if aim else float("nan")
    ok = value >= aim if higher_is_better else value <= aim
    print(f"{what:<42} {value:9.2f} {unit:<3} aim {aim:g} {unit} ({note}): ratio {ratio:.2f} "
          f"{'OK' if ok else 'MISSED'}")


def run(rate: float, seconds: float, route: Path, ride_t: np.ndarray, ride_v: np.ndarray, profile: str | None,
        extra_params: list[str], battery_hz: float = 50.0) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import BatteryState

    from biro_core.rostime import split_s
    from biro_interfaces.msg import Advice, MotorState

    # on the ride's clock, as in a replay of the graph: /clock follows the bus time the feeder plays
    sim = os.environ.get("BENCH_CLOCK", "1") == "1"  # BENCH_CLOCK=0: no /clock, the node on the wall clock (the car)
    args = [sys.executable, "-m", "biro_mpc.node", "--ros-args", "-p", f"route:={route}", "-p",
            f"use_sim_time:={'true' if sim else 'false'}", *extra_params]
    proc = subprocess.Popen(args, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    ctx = Context()
    rclpy.init(args=[], context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    feeder = Node("bench_feeder", context=ctx)
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    motor = feeder.create_publisher(MotorState, "/biro/motor", qos)
    battery = feeder.create_publisher(BatteryState, "/biro/battery", qos)
    clock = feeder.create_publisher(Clock, "/clock", 10)
    got: list = []
    feeder.create_subscription(Advice, "/biro/advice", got.append, qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(feeder)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    spy = None
    try:
        deadline = time.monotonic() + 60.0
        while motor.get_subscription_count() == 0 or feeder.count_publishers("/biro/advice") == 0:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise SystemExit("the mpc node did not come up")
            time.sleep(0.1)
        time.sleep(1.0)  # let it settle: the route is read, the advisor built
        if profile:
            fmt = ["--format", "raw"] if profile.endswith(".txt") else []  # collapsed stacks, for grep and sort
            spy_exe = str(Path(sys.executable).with_name("py-spy"))  # the venv's (pip install py-spy)
            spy = subprocess.Popen([spy_exe, "record", "--pid", str(proc.pid), "--output", profile, *fmt,
                                    "--duration", str(int(seconds)), "--rate", "200", "--nonblocking"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        n = min(int(seconds * rate / 0.02), ride_t.size)
        battery_every = max(1, int(round(50.0 / battery_hz)))
        cpu0, wall0, threads0 = proc_cpu_s(proc.pid), time.perf_counter(), thread_cpu_s(proc.pid)
        for k in range(n):
            m = MotorState()
            m.header.stamp.sec, m.header.stamp.nanosec = split_s(float(ride_t[k]))
            m.vehicle_speed_mps = float(ride_v[k])
            motor.publish(m)
            if sim:
                clock.publish(Clock(clock=m.header.stamp))
            if k % battery_every == 0:
                b = BatteryState()
                b.header.stamp = m.header.stamp
                b.percentage = 0.8
                battery.publish(b)
            lag = wall0 + (k + 1) * 0.02 / rate - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
        bus = float(ride_t[n - 1] - ride_t[0])
        time.sleep(1.0)  # the last advices
        cpu, wall = proc_cpu_s(proc.pid) - cpu0, time.perf_counter() - wall0
        threads = thread_cpu_s(proc.pid)
        by_thread = sorted(((v - threads0.get(k, 0.0), k) for k, v in threads.items()), reverse=True)
        in_run = [a for a in got if a.header.stamp.sec + 1e-9 * a.header.stamp.nanosec >= ride_t[0]]
        solved = [a for a in in_run if a.solve_ms > 0.0]  # the rest: the last plan shifted, the node behind the bus
        ms = np.array([a.solve_ms for a in solved]) if solved else np.zeros(1)
        print(f"== mpc node at {rate:g}x: {bus:.0f} s of bus time in {wall:.0f} s of wall time, {len(in_run)} advices: "
              f"{len(solved)} solved ({sum(a.fallback for a in solved)} of them fell back), "
              f"{len(in_run) - len(solved)} from the shifted plan (behind the bus) ==")
        line(f"advice rate at {rate:g}x (bus time)", len(in_run) / bus, "Hz", RATE_AIM_HZ, "goal >= 5 Hz", True)
        line(f"solved advice rate at {rate:g}x (bus time)", len(solved) / bus, "Hz", RATE_AIM_HZ, "a solve each", True)
        line(f"compute p99 at {rate:g}x", float(np.percentile(ms, 99)), "ms", P99_AIM_MS, "the advice period")
        line(f"compute median at {rate:g}x", float(np.median(ms)), "ms", P99_AIM_MS, "the advice period")
        line(f"node process CPU at {rate:g}x", 100.0 * cpu / wall, "%", CPU_AIM_PCT if rate == 1.0 else 100.0,
             "of a core" + (", goal <= 10 %" if rate == 1.0 else ""))
        main_tid = f"/{proc.pid}"
        print("   by thread: " + ", ".join(f"{k.split('/')[0]}{' (callbacks)' if k.endswith(main_tid) else ''} "
                                         f"{100.0 * c / wall:.1f} %" for c, k in by_thread if c > 0.0))
    finally:
        stop.set()
        spinner.join(timeout=2.0)
        if spy is not None:
            spy.wait(timeout=30)
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        ex.shutdown()
        feeder.destroy_node()
        ctx.try_shutdown()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--route", default=str(ROOT / "bags" / "sample_route.csv"))
    ap.add_argument("--ride", default=str(ROOT / "bags" / "sample_ride.log.gz"))
    ap.add_argument("--seconds-1x", type=float, default=40.0, help="wall (= bus) seconds at 1x")
    ap.add_argument("--seconds-10x", type=float, default=30.0, help="wall seconds at 10x")
    ap.add_argument("--profile", metavar="OUT.svg", help="py-spy flame graph of the node during the 1x run")
    ap.add_argument("--battery-hz", type=float, default=50.0, help="rate of /biro/battery (the bridge's: 50 Hz)")
    ap.add_argument("-p", action="append", default=[], metavar="NAME:=VALUE", help="a node parameter")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    from biro_core.readers import load_ride

    tel = load_ride(args.ride)
    t = np.asarray(tel.column("t_s"), dtype=float)
    v = np.nan_to_num(np.asarray(tel.column("speed_mps"), dtype=float))
    grid = np.arange(t[0], t[-1], 0.02)
    v = np.interp(grid, t, v)
    extra = [x for p in args.p for x in ("-p", p)]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (timings are the machine's)")
    if args.seconds_10x > 0:
        run(10.0, args.seconds_10x, Path(args.route), grid, v, None, extra, args.battery_hz)
    if args.seconds_1x > 0:
        run(1.0, args.seconds_1x, Path(args.route), grid, v, args.profile, extra, args.battery_hz)
    return 0


if __name__ == "__main__":
    sys.exit(main())
