"""MPC benchmark (issue 10): tracking speed and accuracy against its peers, and what eco driving saves.

    .venv/bin/python bench/bench_mpc.py [--quick] [--gekko-python /tmp/gekko-venv/bin/python]
                                        [--eco-cycles paper-route wltc1] [--eco-horizon 10]

Tracking: the paper route, dt 0.2 s, horizons 5 / 10 / 15 s, the plant mismatched as in the issue
(+20 kg, C_r 0.035, C_a 0.48; the controller has the profile's default). The RTI path (one condensed QP
per step) and CasADi + IPOPT on the same problem, not linearised (`TrackingNlp`), each drive the whole
route in closed loop; GEKKO (`remote=False`, APOPT and IPOPT, the paper's APM) solves the same problems at
states sampled from the RTI loop, in its own venv (gekko is no project dependency:
`python3 -m venv /tmp/gekko-venv && /tmp/gekko-venv/bin/pip install gekko numpy`). Each line prints the
figure, its reference and the ratio.

Eco: ±3 km/h on each cycle, full loss model (regen under its SOC gate and 400 N, motor losses, R_i):
battery energy of eco, tracking and the PID on the same car, the offline optimum of the same problem
over the whole cycle (on the car's own model: the limit), stops, band violations, and each saving by
effect (`Evaluation.energy_by_effect`, an exact bookkeeping).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from biro_core.cycles import Cycle, load_cycle
from biro_core.model import Model
from biro_core.mpc.closedloop import LoopSettings, energy_by_effect_wh, offline_limit, run_loop, summary
from biro_core.mpc.physics import Conditions, MpcPhysics
from biro_core.mpc.reference import Reference, reachable
from biro_core.mpc.tracking import TrackingMpc, TrackingNlp, TrackingWeights

MISMATCH = {"extra_mass": {"mass_kg": 20.0}, "rolling": {"c_r": 0.035}, "aero": {"c_a": 0.48}}
ISSUE_TABLE_MS = {"GEKKO APOPT": (37.6, 73.0, 130.0), "GEKKO IPOPT": (29.6, 55.0, 73.0),
                  "CasADi Opti + IPOPT": (4.4, 7.5, 11.8), "OSQP QP": (0.7, 1.1, 1.4)}


def line(what: str, figure: float, unit: str, reference: float, ref_text: str) -> None:
    ratio = figure / reference if reference else float("nan")
    print(f"{what:<46} {figure:>10.4g} {unit:<6} reference {reference:>9.4g} ({ref_text})  ratio {ratio:>8.3g}")


def plant_car() -> Model:
    car = Model("biro")
    for name, values in MISMATCH.items():
        car = car.with_effect(name, values)
    return car


def first_seconds(cycle: Cycle, seconds: float) -> Cycle:
    keep = cycle.t_s <= seconds
    return Cycle(cycle.name, cycle.t_s[keep], cycle.speed_mps[keep], cycle.route, cycle.notes)


def sample_problems(run, phys: MpcPhysics, ref: Reference, horizon_s: float, every: int) -> dict:
    """The RTI loop's states every `every` steps as data for the GEKKO peer (same problem, R from the model)."""
    dt, n = run.settings.dt_s, int(round(horizon_s / run.settings.dt_s))
    log, sim = run.driver.log, run.mpc
    r2 = float(phys.resist(2.0, 0.0) - phys.resist(1.0, 0.0)) / 3.0  # R = r0 + r2·v² for this model
    assert abs(float(phys.resist(3.0, 0.0)) - (float(phys.resist(1.0, 0.0)) + 8.0 * r2)) < 1e-6
    problems = []
    for i in range(1, len(log.t_s), every):
        t0 = log.t_s[i]
        v0 = float(np.interp(t0, sim.t_s, sim.speed))
        d0 = float(np.interp(t0, sim.t_s, sim.distance))
        slope = ref.slope(d0 + ref.distance(t0 + dt * np.arange(n)) - ref.distance(t0))
        r0 = [float(phys.resist(1.0, s)) - r2 for s in slope]
        problems.append({"t0": t0, "v0": v0, "d0": d0, "bias": log.bias_n[i], "f_prev": log.force[i - 1],
                         "target": ref.speed(t0 + dt * np.arange(1, n + 1)).tolist(), "r0": r0})
    lim, w = phys.limits, TrackingWeights()
    return {"n": n, "dt": dt, "eff_mass": phys.eff_mass, "r2": r2, "w_speed": w.speed,
            "w_force": w.force_change / phys.eff_mass**2, "max_brake": lim.max_brake_force_n,
            "max_force": lim.max_force_n, "max_power": lim.max_power_w, "top_speed": lim.top_speed_mps,
            "problems": problems}


def gekko_peer(python: str, data: dict, solver: str) -> list[dict] | None:
    with tempfile.TemporaryDirectory(prefix="bench-mpc-") as tmp:
        path = Path(tmp) / "problems.json"
        path.write_text(json.dumps(data), encoding="utf-8")
        peer = Path(__file__).with_name("gekko_tracking_peer.py")
        done = subprocess.run([python, str(peer), str(path), solver], capture_output=True, text=True, timeout=1800)
    if done.returncode != 0:
        print(f"  GEKKO {solver}: failed ({done.stderr.strip().splitlines()[-1:]})")
        return None
    return json.loads(done.stdout)


def tracking(args: argparse.Namespace) -> None:
    cycle = load_cycle("paper-route")
    if args.quick:
        cycle = first_seconds(cycle, 120.0)
    car, model = plant_car(), Model("biro")
    phys = MpcPhysics(model, Conditions.for_model(model))
    ref = reachable(Reference(cycle), phys)
    print(f"== tracking: {cycle.name} ({cycle.duration_s:.0f} s), dt 0.2 s, plant +20 kg, C_r 0.035, C_a 0.48 ==")
    for col, horizon in enumerate((5.0, 10.0, 15.0)):
        settings = LoopSettings(mode="track", horizon_s=horizon, budget_s=0.1)
        rti = run_loop(cycle, car, settings, controller=TrackingMpc(phys, ref, horizon, 0.2))
        s = summary(rti)
        ms = s["step_ms"]
        print(f"-- horizon {horizon:g} s: RTI {s['steps']} steps, {s['failed_steps']} failed, "
              f"RMSE {s['speed_rmse_kmh']:.3f} km/h (PID {s['pid']['speed_rmse_kmh']:.3f})")
        line(f"RTI p95 step, {horizon:g} s", ms["p95"], "ms", 1.0, "goal ≤ 1 ms")
        line(f"RTI median step, {horizon:g} s", ms["median"], "ms", ISSUE_TABLE_MS["OSQP QP"][col],
             "issue: linearised QP + OSQP")
        line(f"RTI speed RMSE, {horizon:g} s", s["speed_rmse_kmh"], "km/h", 0.15, "goal ≤ 0.15 km/h")
        if not args.no_ipopt:
            nlp = run_loop(cycle, car, settings, controller=TrackingNlp(phys, ref, horizon, 0.2))
            n = summary(nlp)
            print(f"   CasADi+IPOPT: {n['failed_steps']} failed, RMSE {n['speed_rmse_kmh']:.3f} km/h, "
                  f"step {n['step_ms']['median']:.2f} / {n['step_ms']['p95']:.2f} ms (median / p95)")
            line(f"CasADi+IPOPT median / RTI median, {horizon:g} s", n["step_ms"]["median"] / ms["median"], "x",
                 ISSUE_TABLE_MS["CasADi Opti + IPOPT"][col] / ISSUE_TABLE_MS["OSQP QP"][col], "issue: IPOPT / OSQP")
        if args.gekko_python:
            data = sample_problems(rti, phys, ref, horizon, every=max(1, s["steps"] // args.gekko_samples))
            for solver in ("apopt", "ipopt"):
                res = gekko_peer(args.gekko_python, data, solver)
                if not res:
                    continue
                gms = np.array([r["ms"] for r in res])
                failed = sum(not r["ok"] for r in res)
                print(f"   GEKKO {solver.upper()} (remote=False) on {len(res)} sampled states: {failed} failed, "
                      f"{np.median(gms):.1f} / {np.percentile(gms, 95):.1f} ms (median / p95)")
                line(f"GEKKO {solver.upper()} median / RTI median, {horizon:g} s", float(np.median(gms)) / ms["median"],
                     "x", 50.0, "goal ≥ 50x")
                # the same problem: the first forces agree with IPOPT's on the same states
                if not args.no_ipopt:
                    ip = TrackingNlp(phys, ref, horizon, 0.2)
                    diffs = [abs(r["force0"] - float(ip.solve(p["v0"], p["d0"], p["t0"], p["bias"],
                                                               p["f_prev"]).force[0]))
                             for r, p in zip(res, data["problems"]) if r["ok"]]
                    print(f"   GEKKO {solver.upper()} first force vs CasADi+IPOPT: median |ΔF| "
                          f"{np.median(diffs):.2f} N")


def eco(args: argparse.Namespace) -> None:
    car = plant_car()
    for name in args.eco_cycles:
        cycle = load_cycle(name)
        if args.quick:
            cycle = first_seconds(cycle, 200.0)
        print(f"== eco ±3 km/h: {cycle.name} ({cycle.duration_s:.0f} s), horizon {args.eco_horizon:g} s, dt 0.2 s ==")
        start = time.perf_counter()
        e = run_loop(cycle, car, LoopSettings(mode="eco", horizon_s=args.eco_horizon, budget_s=0.2))
        se = summary(e)
        t = summary(run_loop(cycle, car, LoopSettings(mode="track", horizon_s=args.eco_horizon, budget_s=0.1)))
        best, _ = offline_limit(cycle, car, LoopSettings(mode="eco"))
        e_best = best.evaluation.battery_energy_j / 3600.0
        pid, trk, eco_wh = se["pid"]["battery_energy_wh"], t["battery_energy_wh"], se["battery_energy_wh"]
        print(f"   eco {eco_wh:.2f} Wh, tracking {trk:.2f} Wh, PID {pid:.2f} Wh, offline optimum {e_best:.2f} Wh "
              f"({time.perf_counter() - start:.0f} s wall)")
        print(f"   eco: {se['failed_steps']} failed of {se['steps']}, step {se['step_ms']['median']:.1f} / "
              f"{se['step_ms']['p95']:.1f} ms (median / p95); distance {se['distance_m']:.1f} m "
              f"(reference {se['reference_distance_m']:.1f} m); offline distance {best.distance[-1]:.1f} m")
        saving_pid = 100.0 * (pid - eco_wh) / pid
        saving_best = 100.0 * (pid - e_best) / pid
        line("eco saving vs PID", saving_pid, "%", 6.6, "issue: 6.6 % closed loop, no regen")
        line("eco saving vs tracking MPC", 100.0 * (trk - eco_wh) / trk, "%", 6.6, "issue: 6.6 %")
        line("offline optimum saving vs PID", saving_best, "%", 8.8, "issue: 8.8 % offline")
        line("closed loop gap to the optimum", saving_best - saving_pid, "pt", 1.0, "goal ≤ 1 point")
        line("max stop error", se["max_stop_error_m"], "m", 1.0, "goal ≤ 1 m")
        line("band violations", se["band_violation_s"], "s", 1.0, "goal ≤ 1 s")
        by_eco, by_pid = energy_by_effect_wh(e.mpc), energy_by_effect_wh(e.pid)
        by_best = energy_by_effect_wh(best)
        print("   saving by effect, Wh (PID − eco | PID − offline optimum):")
        for key in by_pid:
            eco_k, best_k = by_pid[key] - by_eco.get(key, 0.0), by_pid[key] - by_best.get(key, 0.0)
            print(f"     {key:<16} {eco_k:>8.2f} | {best_k:>8.2f}")


def _spin(executor, stop) -> None:
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)


def node(args: argparse.Namespace) -> None:
    """The mpc node in-process on the paper route's route file, fed the PID's ride as /biro/motor at 50 Hz of
    bus time, at 10x and at 1x: advice rate in bus time, solve time p99, the process CPU at 1x."""
    import os
    import threading

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from biro_core.rostime import split_s
    from biro_core.routefile import RouteFile, write_route
    from biro_core.simulate import simulate
    from biro_interfaces.msg import Advice, MotorState
    from biro_mpc.node import MpcNode

    cycle = load_cycle("paper-route")
    sim = simulate(Model("biro"), cycle, dt=0.02)
    d = np.arange(0.0, cycle.route.length_m, 10.0)
    stops = np.zeros(d.size)
    for i in np.flatnonzero(np.diff((sim.speed < 0.05).astype(int)) == 1):
        stops[np.argmin(np.abs(d - sim.distance[i]))] = 1.0
    columns = {"distance_m": d, "elevation_m": np.asarray(cycle.route.at(d)[0], dtype=float),
               "speed_limit_mps": np.full(d.size, 29.0 / 3.6), "stop": stops}
    with tempfile.TemporaryDirectory(prefix="bench-mpc-node-") as tmp:
        path = Path(tmp) / "paper.route.csv"
        write_route(path, RouteFile(columns=columns, meta={"vehicle": "biro", "soc_pct": "80"}))
        for speedup, seconds in ((10.0, 60.0), (1.0, args.node_seconds)):
            ctx = Context()
            rclpy.init(args=[], context=ctx, signal_handler_options=SignalHandlerOptions.NO)
            node = MpcNode(context=ctx, parameter_overrides=[Parameter("route", value=str(path))])
            feeder = Node("feeder", context=ctx)
            qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
            pub = feeder.create_publisher(MotorState, "/biro/motor", qos)
            got: list = []
            feeder.create_subscription(Advice, "/biro/advice", got.append, qos)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            ex.add_node(feeder)
            stop = threading.Event()
            spinner = threading.Thread(target=_spin, args=(ex, stop))
            spinner.start()
            n = int(seconds * speedup / 0.02)
            cpu0, wall0 = time.process_time(), time.perf_counter()
            for k in range(min(n, sim.t_s.size)):
                m = MotorState()
                m.header.stamp.sec, m.header.stamp.nanosec = split_s(float(sim.t_s[k]))
                m.vehicle_speed_mps = float(sim.speed[k])
                pub.publish(m)
                lag = wall0 + (k + 1) * 0.02 / speedup - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
            time.sleep(0.5)
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
            stop.set()
            spinner.join()
            ms = np.asarray(node.advisor.stats.solve_ms)
            bus = float(sim.t_s[min(n, sim.t_s.size) - 1])
            print(f"== node at {speedup:g}x: {bus:.0f} s of bus time in {wall:.0f} s, {len(got)} advices, "
                  f"{node.advisor.stats.failures} failed ==")
            line(f"advice rate at {speedup:g}x (bus time)", len(got) / bus, "Hz", 5.0, "goal ≥ 5 Hz")
            line(f"solve p99 at {speedup:g}x", float(np.percentile(ms, 99)), "ms", 200.0, "the 0.2 s step")
            if speedup == 1.0:
                line("process CPU at 1x (node + feeder)", 100.0 * cpu / wall, "%", 10.0, "goal ≤ 10 % of a core")
                line("the controller's solves (wall) at 1x", 0.1 * float(np.sum(ms)) / wall, "%", 10.0,
                     "goal ≤ 10 % of a core")
                line("the controller's solves (CPU) at 1x", 100.0 * node.advisor.stats.cpu_s / wall, "%", 10.0,
                     "goal ≤ 10 % of a core")
            ex.shutdown()
            node.destroy_node()
            feeder.destroy_node()
            ctx.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the first 120 s (tracking) / 200 s (eco) only")
    parser.add_argument("--gekko-python", help="a Python with gekko installed (its own venv)")
    parser.add_argument("--gekko-samples", type=int, default=40, help="closed-loop states GEKKO solves per horizon")
    parser.add_argument("--no-ipopt", action="store_true")
    parser.add_argument("--skip", choices=("tracking", "eco", "node"), action="append", default=[])
    parser.add_argument("--node-seconds", type=float, default=30.0, help="bus (= wall) seconds of the 1x run")
    parser.add_argument("--eco-cycles", nargs="+", default=["paper-route", "wltc1"])
    parser.add_argument("--eco-horizon", type=float, default=10.0)
    args = parser.parse_args()
    if "tracking" not in args.skip:
        tracking(args)
    if "eco" not in args.skip:
        eco(args)
    if "node" not in args.skip:
        node(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
