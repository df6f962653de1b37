"""CPU and memory of each node (issue 13 item 6): a replayed ride through `biro launch --record --route`,
every node's CPU time and RSS sampled from /proc (psutil) while it runs. Prints, per node and rate, the
CPU % of one core and the RSS growth, against the aims: <= 5 % of a core at 1x (the mpc node: 10 %,
issue 10), and <= 5 MB RSS growth over a one-hour ride at 10x.

    .venv/bin/python bench/bench_nodes.py                  # 1x over 60 s of ride, 10x over 600 s (~2.5 min)
    .venv/bin/python bench/bench_nodes.py --ride-1x 300 --ride-10x 3600   # the full hour (~11 min)
    .venv/bin/python bench/bench_nodes.py --log bags/sample_ride.log.gz --route bags/sample_route.csv --rate 2
        # one replay of a given log (behaviour before/after a change: its final energies)
    .venv/bin/python bench/bench_nodes.py --ride-1x 120 --ride-10x 0 --profile dynamics,can_bridge --profile-dir P
        # and py-spy (--native) on those nodes for 30 s after the warm-up: P/NODE_RATEx.txt, summarized
    .venv/bin/python bench/bench_nodes.py --inprocess dynamics --rate 10 --ride-10x 3600 [--trace]
        # that node in this process (the graph launched beside it, its own copy of the node too), with
        # Python's garbage collections counted and timed, and with --trace tracemalloc: what grows
    .venv/bin/python bench/bench_nodes.py --micro      # us per message: rclpy's deserialize_message vs rawmsg
    .venv/bin/python bench/bench_nodes.py --feed-dynamics 3600 --trace
        # the dynamics node alone, fed an hour of serialized messages straight into its callbacks (no DDS, no
        # queues): whether its own (Python) state grows over a ride

The ride is simulated (bench/fault_table.make_ride_log: 6..14 m/s, no long stop) and its route file
(contract section 8) made from it as a planner would know it (biro_core.routefile.route_from_ride, a
15 m/s speed limit), so the mpc and predictor nodes run as in `make demo` (`--route ''`: without them).

CPU %: CPU seconds (user + system, the node's process) / wall seconds of the replay, from the
first to the last frame (start-up excluded: the node's imports are not its steady load).
RSS growth: RSS at the end minus RSS once the first 20 % of the ride is through (warm-up: caches,
queues at their depth), extrapolated linearly to a one-hour ride, which is what a shorter run can
say (a leak that is not linear would be missed: run the full hour for the record).
The final /biro/energy of each replay (from the recorded bags: measured and modeled energy, distance) is
printed too, so a change that must not alter the estimates can be checked on the same runs.
The machine's load average is printed before and after each replay: other processes competing for
the cores make every figure higher (cold caches, more wake-ups per message), so compare runs made in
the same conditions (docs/performance.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

CPU_AIM_PCT = 5.0
CPU_AIMS_PCT = {"mpc": 10.0}  # issue 10: the eco-driving MPC may take 10 % of a core at 1x
RSS_AIM_MB = 5.0
# the launcher's children, by the module each runs (`python -m MODULE`)
NODES = {"can_bridge": "biro_can_bridge.node", "elevation": "biro_elevation.node", "dynamics": "biro_dynamics.node",
         "recorder": "biro_bringup.recorder", "mpc": "biro_mpc.node", "predictor": "biro_predictor.node"}
ROUTE_SPEED_LIMIT_MPS = 15.0
HERE = Path(__file__).resolve().parent


def _fault_table():
    spec = importlib.util.spec_from_file_location("fault_table", HERE / "fault_table.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fault_table"] = mod
    spec.loader.exec_module(mod)
    return mod


def make_route(log: Path) -> Path:
    """The route file of the simulated ride `log` (its CSV beside it), with a speed limit over the whole of it."""
    import numpy as np

    from biro_core.routefile import route_from_ride, write_route
    from biro_core.telemetry import read_telemetry

    out = log.with_suffix(".route.csv")
    if not out.exists():
        route = route_from_ride(read_telemetry(log.with_suffix(".csv")), step_m=5.0, stops=True)
        route.columns["speed_limit_mps"] = np.full(route.distance_m.size, ROUTE_SPEED_LIMIT_MPS)
        write_route(out, route)
    return out


def node_pid(launcher: int, node: str) -> int | None:
    """The pid of the launcher's child running `node` (None while it is not started)."""
    for pid, cmd in _fault_table()._children(launcher).items():
        if f" -m {NODES[node]} " in f" {cmd} ":
            return pid
    return None


IDLE_FRAMES = ("pthread_cond_timedwait", "pthread_cond_wait", "epoll_wait", "__poll", "select (")


def summarize_profile(path: Path, top: int = 25) -> str:
    """A py-spy raw (collapsed) profile: the share of idle samples (waiting in the executor) and, of the
    active ones, the functions with the largest inclusive share."""
    total = idle = 0
    incl: dict[str, int] = {}
    for line in path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack:
            continue
        count = int(n)
        total += count
        frames = stack.split(";")
        if any(f.startswith(IDLE_FRAMES) for f in frames):
            idle += count
            continue
        for name in {f.split(" (")[0] + " (" + f.split(" (")[1].split(":")[0] + ")" if " (" in f else f
                     for f in frames[1:]}:
            incl[name] = incl.get(name, 0) + count
    active = total - idle
    out = [f"{path.name}: {total} samples, {100.0 * idle / max(total, 1):.0f} % idle; of the {active} active:"]
    for name, c in sorted(incl.items(), key=lambda kv: -kv[1])[:top]:
        out.append(f"  {100.0 * c / max(active, 1):5.1f} %  {name}")
    return "\n".join(out)


def _py_spy() -> str:
    import shutil

    return os.environ.get("PY_SPY") or shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")


def measure(log: Path, rate: float, ride_s: float, work: Path, route: Path | None = None,
            profile: tuple[str, ...] = (), profile_dir: Path | None = None,
            profile_s: float = 30.0) -> dict[str, dict[str, float]]:
    """Replay `log` at `rate`; per node: cpu_pct (of one core), rss_start_mb, rss_end_mb, growth_mb.
    `profile`: nodes to run py-spy on (profile_s seconds, from the end of the warm-up) into profile_dir."""
    import psutil

    record = work / f"bags_{rate:g}"
    cmd = [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", str(rate), "--record",
           str(record)]
    if route is not None:
        cmd += ["--route", str(route)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    procs: dict[str, psutil.Process] = {}
    first: dict[str, tuple[float, float]] = {}  # node -> (wall, cpu s) once the replay runs
    warm: dict[str, float] = {}
    last: dict[str, tuple[float, float, float]] = {}  # node -> (wall, cpu s, rss MB)
    t_replay = None
    wall_ride = ride_s / rate
    spies: list[subprocess.Popen] = []
    series: dict[str, dict[int, float]] = {}  # node -> RSS MB at each tenth of the ride
    while proc.poll() is None:
        time.sleep(0.25)
        if t_replay is None and any("can_bridge" in ln and "publishing" in ln for ln in lines):
            t_replay = time.monotonic()
        for node in NODES:
            if node not in procs:
                pid = node_pid(proc.pid, node)
                if pid:
                    procs[node] = psutil.Process(pid)
            p = procs.get(node)
            if p is None or t_replay is None:
                continue
            try:
                ct = p.cpu_times()
                cpu = ct.user + ct.system
                rss = p.memory_info().rss / 1e6
            except psutil.Error:
                continue
            now = time.monotonic()
            first.setdefault(node, (now, cpu))
            if node not in warm and now - t_replay >= 0.2 * wall_ride:
                warm[node] = rss
                if node in profile:
                    out = profile_dir / f"{node}_{rate:g}x.txt"
                    spies.append(subprocess.Popen([_py_spy(), "record", "--native", "--idle", "--format", "raw",
                                                   "-r", "200", "-d", f"{profile_s:g}", "-o", str(out), "-p",
                                                   str(p.pid)], stdout=subprocess.DEVNULL,
                                                  stderr=subprocess.DEVNULL))
            if now - t_replay <= wall_ride + 0.5:
                last[node] = (now, cpu, rss)
                decile = min(10, int(10.0 * (now - t_replay) / wall_ride))
                series.setdefault(node, {}).setdefault(decile, rss)
    reader.join(timeout=5)
    for spy in spies:
        spy.wait(timeout=profile_s + 30)
    out = {}
    for node, (w1, c1, rss1) in last.items():
        w0, c0 = first[node]
        rss0 = warm.get(node, rss1)
        grow = rss1 - rss0
        ride_covered_h = 0.8 * ride_s / 3600.0
        out[node] = {"rss_series": [series[node][d] for d in sorted(series.get(node, {}))],
                     "cpu_pct": 100.0 * (c1 - c0) / max(w1 - w0, 1e-9), "rss_start_mb": rss0, "rss_end_mb": rss1,
                     "growth_mb": grow, "growth_per_hour_mb": grow / ride_covered_h if ride_covered_h else 0.0}
    if proc.returncode:
        print("".join(lines[-20:]), file=sys.stderr)
    return out


def final_energy(record: Path) -> dict[str, float] | None:
    """The last /biro/energy (by header stamp) in the bags under `record`: its energies and distance; with the
    dynamics node's last /diagnostics counts (samples, unpaired_samples: without battery data, rejected_stamps)."""
    from biro_bringup.bagio import read_messages

    last = None
    counts: dict[str, str] = {}
    for meta in sorted(record.rglob("metadata.yaml")):
        for topic, _type, _t, m in read_messages(meta.parent, topics=["/biro/energy", "/diagnostics"]):
            if topic == "/diagnostics":
                for st in m.status:
                    if st.name.endswith("dynamics: estimate"):
                        counts.update({kv.key: kv.value for kv in st.values
                                       if kv.key in ("samples", "unpaired_samples", "rejected_stamps")})
                continue
            t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
            if last is None or t >= last["t_s"]:
                last = {"t_s": t, "measured_energy_j": m.measured_energy_j, "modeled_energy_j": m.modeled_energy_j,
                        "distance_m": m.distance_m}
    if last is not None:
        last["counts"] = counts
    return last


def log_span_s(log: Path) -> float:
    """Seconds from the first to the last frame of a candump log (.log or .log.gz)."""
    import gzip

    opener = gzip.open if log.suffix == ".gz" else open
    first = last = None
    with opener(log, "rt") as f:
        for line in f:
            if line.startswith("("):
                t = float(line[1:line.index(")")])
                first = t if first is None else first
                last = t
    if first is None:
        raise SystemExit(f"{log}: no candump frames")
    return last - first


NODE_CLASSES = {"dynamics": ("biro_dynamics.node", "DynamicsNode"),
                "elevation": ("biro_elevation.node", "ElevationNode"),
                "recorder": ("biro_bringup.recorder", "RecorderNode")}


def _rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _print_growth(since, top: int) -> None:
    """tracemalloc's traced total and the `top` allocation sites grown since the snapshot `since`."""
    import tracemalloc

    cur, peak = tracemalloc.get_traced_memory()
    print(f"  tracemalloc: traced {cur / 1e6:.2f} MB (peak {peak / 1e6:.2f}); growth since the warm-up:")
    for st in tracemalloc.take_snapshot().compare_to(since, "traceback")[:top]:
        print(f"  {st.size_diff / 1e3:+9.1f} kB {st.count_diff:+7d} blocks")
        for ln in st.traceback.format()[-top:]:
            print("      " + ln)


def inprocess(name: str, log: Path, rate: float, ride_s: float, work: Path, trace: bool) -> None:
    """Run node `name` in this process beside a launched replay of `log` (which has its own copy of the node,
    no --record: an in-process recorder is the recording); print its CPU, its garbage collections (count and
    time per generation) and RSS over the ride after the warm-up, and with `trace` what tracemalloc saw grow."""
    import gc
    import tracemalloc

    import rclpy
    from rclpy.parameter import Parameter

    from biro_ros.noderunner import make_executor

    stats = {g: [0, 0.0] for g in range(3)}
    t_gc = [0.0]

    def on_gc(phase: str, info: dict) -> None:
        if phase == "start":
            t_gc[0] = time.perf_counter()
        else:
            st = stats[info["generation"]]
            st[0] += 1
            st[1] += time.perf_counter() - t_gc[0]

    if trace:
        tracemalloc.start(10)
    rclpy.init()
    mod, cls = NODE_CLASSES[name]
    overrides = [Parameter("use_sim_time", value=True)]
    if name == "recorder":
        overrides.append(Parameter("output_dir", value=str(work / "inprocess_rides")))
    node = getattr(importlib.import_module(mod), cls)(parameter_overrides=overrides)
    ex = make_executor(None)
    ex.add_node(node)
    cmd = [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", str(rate)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    wall = ride_s / rate
    t0 = warm = None
    try:
        while proc.poll() is None:
            ex.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if t0 is None and any("can_bridge" in ln and "publishing" in ln for ln in lines):
                t0 = now
            if t0 is None:
                continue
            if warm is None and now - t0 >= 0.2 * wall:
                gc.callbacks.append(on_gc)
                warm = (now, time.process_time(), _rss_mb(), tracemalloc.take_snapshot() if trace else None)
                print(f"warm: RSS {warm[2]:.1f} MB, load {_load()}", flush=True)
            if now - t0 >= wall:
                break
        if warm is None:
            raise SystemExit("the replay ended before its warm-up: " + "".join(lines[-20:]))
        now, cpu, rss = time.monotonic(), time.process_time(), _rss_mb()
        gc.callbacks.remove(on_gc)
        span = now - warm[0]
        print(f"{name} in process, {rate:g}x, {0.8 * ride_s:.0f} s of ride after the warm-up ({span:.0f} s wall): "
              f"CPU {100.0 * (cpu - warm[1]) / span:.1f} % of a core (with this process's spinning and tracing), "
              f"RSS {warm[2]:.1f} -> {rss:.1f} MB ({rss - warm[2]:+.2f}), load {_load()}")
        for g, (n, t) in stats.items():
            print(f"  gc generation {g}: {n} collections, {1e3 * t:.1f} ms ({100.0 * t / span:.2f} % of a core), "
                  f"{1e6 * t / max(n, 1):.0f} us each")
        print(f"  gc objects tracked now: {len(gc.get_objects())}")
        if trace:
            _print_growth(warm[3], top=8)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=60)
        close = getattr(node, "close", None)
        if close is not None:
            close()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()


def feed_dynamics(ride_s: float, trace: bool, seed: int = 5) -> None:
    """The dynamics node in this process, its raw callbacks fed `ride_s` of a ride (motor, battery, elevation
    at 50 Hz with 0.3 ms stamp jitter, temperature and pressure at 10 Hz) as CDR bytes: RSS and (trace)
    tracemalloc after 20 % of it and at its end, so what its own state does over a ride is seen without the
    middleware's queues."""
    import math
    import tracemalloc

    import numpy as np
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState, FluidPressure, Temperature

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import ElevationEstimate, MotorState
    from biro_ros import rawmsg

    def cdr(msg: Any, sec: int, nsec: int, **fields: Any) -> bytes:
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nsec, "base_link"
        for k, v in fields.items():
            setattr(msg, k, v)
        return serialize_message(msg)

    rng = np.random.default_rng(seed)
    rclpy.init()
    if trace:
        tracemalloc.start(10)
    node = DynamicsNode(parameter_overrides=[Parameter("use_sim_time", value=True)])
    lay = {"battery": rawmsg.BATTERY_STATE, "elevation": rawmsg.ELEVATION_ESTIMATE, "temperature": rawmsg.TEMPERATURE,
           "pressure": rawmsg.FLUID_PRESSURE}
    t0 = 1.7e9
    n = int(ride_s * 50)
    warm = None
    cpu0 = time.process_time()
    try:
        for k in range(n):
            t = t0 + 0.02 * k + float(rng.uniform(0.0, 3e-4))
            sec, nsec = int(t), int(round((t - int(t)) * 1e9)) % 1_000_000_000
            v = 10.0 + 4.0 * math.sin(0.02 * k / 7.0)
            node.on_input_fields("battery", lay["battery"].decode(cdr(
                BatteryState(), sec, nsec, voltage=50.0, current=-20.0 - 5.0 * math.sin(0.02 * k / 3.0),
                percentage=0.8, location="Biro 48 V pack")))
            node.on_input_fields("elevation", lay["elevation"].decode(cdr(
                ElevationEstimate(), sec, nsec, slope=0.01 * math.sin(0.02 * k / 30.0), slope_std=0.002)))
            if k % 5 == 0:
                node.on_input_fields("temperature", lay["temperature"].decode(cdr(
                    Temperature(), sec, nsec, temperature=15.0)))
                node.on_input_fields("pressure", lay["pressure"].decode(cdr(
                    FluidPressure(), sec, nsec, fluid_pressure=98000.0)))
            node.on_motor_raw(cdr(MotorState(), sec, nsec, vehicle_speed_mps=v))
            if warm is None and k >= 0.2 * n:
                warm = (_rss_mb(), tracemalloc.take_snapshot() if trace else None, k)
        rss = _rss_mb()
        span = (n - warm[2]) / 50.0
        print(f"dynamics fed {ride_s:g} s of ride ({node.samples} samples, {time.process_time() - cpu0:.1f} s CPU): "
              f"RSS {warm[0]:.2f} -> {rss:.2f} MB over the last {span:.0f} s of ride ({rss - warm[0]:+.2f} MB, "
              f"{(rss - warm[0]) * 3600.0 / span:+.2f} MB per ride hour); buffers: estimator {len(node.est.buf)} "
              f"samples (array {node.est._tb.size}), fit coefficients cached {len(node.est._coeff_cache)}, pairing "
              f"{ {k: len(h) for k, h in node.pairing.history.items()} }, pending {len(node.pairing.pending)}")
        if trace:
            _print_growth(warm[1], top=6)
    finally:
        node.destroy_node()
        rclpy.shutdown()


def micro() -> None:
    """CPU per message of rclpy's deserialize_message against biro_ros.rawmsg's read, per layout (best of 5)."""
    import timeit

    from rclpy.serialization import deserialize_message, serialize_message

    from biro_ros import rawmsg

    for lay in (rawmsg.MOTOR_STATE, rawmsg.BATTERY_STATE, rawmsg.ELEVATION_ESTIMATE, rawmsg.TEMPERATURE):
        msg = lay.msg_class()()
        msg.header.frame_id = "base_link"
        raw = serialize_message(msg)
        cls = lay.msg_class()
        full = min(timeit.repeat(lambda r=raw, c=cls: deserialize_message(r, c), number=2000, repeat=5)) / 2000
        read = min(timeit.repeat(lambda r=raw, rd=lay.read: rd(r), number=2000, repeat=5)) / 2000
        print(f"{lay.msg_type:<40} deserialize_message {1e6 * full:6.1f} us   rawmsg read {1e6 * read:5.1f} us")
    print(f"load average: {_load()}")


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ride-1x", type=float, default=60.0, help="ride seconds replayed at 1x")
    ap.add_argument("--ride-10x", type=float, default=600.0, help="ride seconds replayed at 10x")
    ap.add_argument("--route", default=None, help="route file ('' = none: no mpc advice, no range prediction); "
                    "default: the simulated ride's own")
    ap.add_argument("--log", default=None, help="replay this candump log (once, at --rate) instead of the "
                    "simulated rides")
    ap.add_argument("--rate", type=float, default=2.0, help="with --log: the replay rate")
    ap.add_argument("--profile", default="", help="comma-separated nodes to profile with py-spy --native "
                    "(env PY_SPY: its path); adds its own load to the CPU figures")
    ap.add_argument("--profile-dir", default=".", help="where the raw profiles go")
    ap.add_argument("--profile-s", type=float, default=30.0, help="seconds of each profile")
    ap.add_argument("--inprocess", default="", choices=["", *NODE_CLASSES], help="run this node in this process "
                    "(garbage collections, RSS, --trace: tracemalloc) beside a launched replay at --rate of a "
                    "--ride-10x s ride")
    ap.add_argument("--trace", action="store_true", help="with --inprocess or --feed-dynamics: tracemalloc (slows "
                    "the node)")
    ap.add_argument("--micro", action="store_true", help="only the per-message decoding micro-benchmark")
    ap.add_argument("--feed-dynamics", type=float, default=0.0, help="seconds of ride fed to the dynamics node's "
                    "callbacks in this process (no graph)")
    args = ap.parse_args(argv)
    profile = tuple(n for n in args.profile.split(",") if n)
    unknown = set(profile) - set(NODES)
    if unknown:
        ap.error(f"--profile: unknown node(s) {sorted(unknown)}; known: {sorted(NODES)}")
    sys.path.insert(0, str(HERE.parent / "tests"))
    import conftest  # noqa: F401 - a ROS domain of our own (flock), LOCALHOST, a temp log dir

    ft = _fault_table()
    if args.micro:
        micro()
        return 0
    if args.feed_dynamics:
        feed_dynamics(args.feed_dynamics, args.trace)
        return 0
    if args.inprocess:
        with tempfile.TemporaryDirectory(prefix="biro-bench-nodes-") as tmp:
            log = Path(args.log).resolve() if args.log else ft.make_ride_log(Path(tmp), args.ride_10x)
            ride_s = log_span_s(log) if args.log else args.ride_10x
            inprocess(args.inprocess, log, args.rate, ride_s, Path(tmp), args.trace)
        return 0
    print(f"load average before: {_load()} on {os.cpu_count()} cores (CPU % is CPU time, not a share of a busy "
          "machine)", flush=True)
    rows = []
    loads = []
    energies = []
    with tempfile.TemporaryDirectory(prefix="biro-bench-nodes-") as tmp:
        runs = tuple((r, sec) for r, sec in ((1.0, args.ride_1x), (10.0, args.ride_10x)) if sec > 0) \
            if args.log is None else ((args.rate, log_span_s(Path(args.log))),)
        for rate, ride_s in runs:
            if args.log is None:
                log = ft.make_ride_log(Path(tmp), ride_s)
                route = make_route(log) if args.route is None else (Path(args.route) if args.route else None)
            else:
                log, route = Path(args.log).resolve(), (Path(args.route).resolve() if args.route else None)
            before = _load()
            res = measure(log, rate, ride_s, Path(tmp), route, profile, Path(args.profile_dir).resolve(),
                          args.profile_s)
            loads.append(f"{rate:g}x: load {before} before, {_load()} after")
            e = final_energy(Path(tmp) / f"bags_{rate:g}")
            energies.append(f"{rate:g}x: " + ("no /biro/energy recorded" if e is None else
                            f"t {e['t_s']:.3f} s, measured {e['measured_energy_j']:.6f} J, modeled "
                            f"{e['modeled_energy_j']:.6f} J, distance {e['distance_m']:.6f} m, dynamics {e['counts']}"))
            for node in NODES:
                if node in res:
                    rows.append((rate, ride_s, node, res[node]))
    print(f"{'node':<11} {'rate':>4} {'ride s':>7} {'CPU % core':>10} {'aim':>5} {'ratio':>6}   "
          f"{'RSS MB':>7} {'growth MB':>9} {'per ride h':>10} {'aim':>5} {'ratio':>6}")
    for rate, ride_s, node, r in rows:
        cpu_aim = CPU_AIMS_PCT.get(node, CPU_AIM_PCT) * rate
        print(f"{node:<11} {rate:>3g}x {ride_s:>7.0f} {r['cpu_pct']:>10.1f} {cpu_aim:>5.0f} "
              f"{r['cpu_pct'] / cpu_aim:>6.2f}   {r['rss_end_mb']:>7.1f} {r['growth_mb']:>9.2f} "
              f"{r['growth_per_hour_mb']:>10.2f} {RSS_AIM_MB:>5.0f} {r['growth_per_hour_mb'] / RSS_AIM_MB:>6.2f}")
    print("aims: CPU <= 5 % of one core at 1x, the mpc 10 % (10x: shown against 10 x the aim, i.e. the same work "
          "per ride second); RSS growth <= 5 MB per one-hour ride at 10x (extrapolated linearly from the run's "
          "last 80 %)")
    print("final /biro/energy:", "; ".join(energies))
    print("RSS MB at each tenth of the ride (a leak climbs steadily, a queue's high-water mark in steps):")
    for rate, _ride_s, node, r in rows:
        print(f"  {node:<11} {rate:>3g}x " + " ".join(f"{x:.1f}" for x in r["rss_series"]))
    for rate, _ride_s in runs:
        for node in profile:
            path = Path(args.profile_dir) / f"{node}_{rate:g}x.txt"
            print(summarize_profile(path) if path.exists() else f"{path}: no profile (py-spy: {_py_spy()})")
    print("load average (1, 5, 15 min) on", os.cpu_count(), "cores:", "; ".join(loads))
    return 0


if __name__ == "__main__":
    sys.exit(main())
