"""`make demo`: the whole graph on the bundled sample ride, no car needed, then a short summary.

Runs `biro launch --replay bags/sample_ride.log.gz --route bags/sample_route.csv --rate R --record
out/demo/run_*` (the nodes' state kept in that run folder, never another run's), then reads the
recorded bag: distance, battery energy measured vs modeled, SOC and energy by effect from the
/biro/energy messages of the dynamics node (falling back to /biro/motor and /biro/battery when no
/biro/energy was recorded, and saying so); the mpc node's advice (/biro/advice) and the predictor's
energy and range (/biro/range) against the measured energy. While the graph replays, the eco MPC
drives the ride's own speed on the virtual car (`biro mpc --cycle ride.csv --mode eco`, the same core
as the node, its horizon) beside the PID: what following the advice would have saved on this ride.
The route file is made by bags/make_sample_route.py.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from biro_core.errors import BiroInputError
from biro_core.rostime import NS_PER_S

DEFAULT_LOG = Path("bags/sample_ride.log.gz")
DEFAULT_ROUTE = Path("bags/sample_route.csv")
ADVICE_HORIZON_S = 10.0  # the mpc node's default horizon: the saving is that of the advice it gives
CHECKPOINTS = (0.25, 0.5, 0.75)
OFFLINE_BUDGET_S = 60.0
SAVING_NICE = 10


def summarize(bag: Path) -> list[str]:
    """Summary lines of one recorded ride (values from the bag only)."""
    from biro_bringup.bagio import read_messages
    from biro_bringup.export import read_bag_series

    lines = [f"ride bag: {bag}"]
    energy: list[Any] = []
    for _topic, _type, _t, msg in read_messages(bag, topics=["/biro/energy"]):
        energy.append(msg)
    series, facts = read_bag_series(bag)
    motor, batt = series.get("/biro/motor"), series.get("/biro/battery")
    ride_s = measured_j = None
    if motor is not None and len(motor["t"]) > 1:
        t = motor["t"] / NS_PER_S
        dist = float(np.trapezoid(np.nan_to_num(motor["speed_mps"]), t))
        ride_s = float(t[-1] - t[0])
        lines.append(f"duration {t[-1] - t[0]:.1f} s, distance {dist / 1000:.3f} km (from /biro/motor), "
                     f"max speed {np.nanmax(motor['speed_mps']) * 3.6:.1f} km/h")
    if batt is not None and len(batt["t"]) > 1:
        tb = batt["t"] / NS_PER_S
        p = batt["battery_voltage_v"] * batt["battery_current_a"]  # positive discharging
        e_meas = measured_j = float(np.trapezoid(np.nan_to_num(p), tb))
        soc = batt["soc_pct"]
        soc = soc[~np.isnan(soc)]
        soc_txt = f", SOC {soc[0]:.1f} -> {soc[-1]:.1f} %" if soc.size else ""
        lines.append(f"battery energy measured {e_meas / 3600:.1f} Wh (from /biro/battery){soc_txt}")
    if not energy:
        lines.append("no /biro/energy messages in the bag (dynamics node not running?): no modeled energy")
        return lines + advice_lines(bag, ride_s) + range_lines(bag, measured_j)
    last = energy[-1]
    measured_j = measured_j or last.measured_energy_j  # the recorded V·I itself first: it misses no estimate
    e_m, e_mod = last.measured_energy_j, last.modeled_energy_j
    err = 100.0 * (e_mod - e_m) / e_m if e_m else math.nan
    lines.append(f"/biro/energy ({len(energy)} messages): distance {last.distance_m / 1000:.3f} km, "
                 f"measured {e_m / 3600:.1f} Wh, modeled {e_mod / 3600:.1f} Wh ({err:+.1f} %)")
    lines.append(f"SOC measured {100 * energy[0].measured_soc:.1f} -> {100 * last.measured_soc:.1f} %, "
                 f"modeled {100 * energy[0].modeled_soc:.1f} -> {100 * last.modeled_soc:.1f} %")
    over = sum(1 for m in energy if m.over_demand)
    if over:
        lines.append(f"over demand (pack cannot deliver the modeled power) in {over} of {len(energy)} updates")
    if last.effect_names:
        parts = [f"{n} {e / 3600:+.1f} Wh" for n, e in zip(last.effect_names, last.effect_energy_j, strict=False)]
        lines.append("energy by effect: " + ", ".join(parts))
    return lines + advice_lines(bag, ride_s) + range_lines(bag, measured_j)


def advice_lines(bag: Path, ride_s: float | None) -> list[str]:
    """The mpc node's advice in the bag: how many, at what rate of bus time, how fast they were computed."""
    from biro_bringup.bagio import read_messages

    advice = [msg for _topic, _type, _t, msg in read_messages(bag, topics=["/biro/advice"])]
    if not advice:
        return ["no /biro/advice in the bag (no route given, or the mpc node did not run)"]
    solved = [a for a in advice if a.solve_ms > 0.0]  # the others: the last plan shifted (the node behind the bus)
    ms = np.array([a.solve_ms for a in solved]) if solved else np.zeros(1)
    rate = f", {len(advice) / ride_s:.2f} Hz of bus time" if ride_s else ""
    return [f"/biro/advice ({advice[0].mode}): {len(advice)} advices{rate}; {len(solved)} solved (compute "
            f"{np.median(ms):.1f} ms median / {np.percentile(ms, 99):.1f} ms p99, {sum(a.fallback for a in solved)} "
            f"over budget), {len(advice) - len(solved)} from the last plan shifted (the node behind the bus)"]


def range_lines(bag: Path, measured_j: float | None) -> list[str]:
    """The predictor's /biro/range in the bag: the prediction at the start and at checkpoints, against the
    ride's measured energy (J inside, Wh printed)."""
    from biro_bringup.bagio import read_messages

    ranges = [msg for _topic, _type, _t, msg in read_messages(bag, topics=["/biro/range"])]
    if not ranges:
        return ["no /biro/range in the bag (no route given, or the predictor node did not run)"]
    frac = np.array([r.fraction for r in ranges])

    def err(e_j: float) -> str:
        return f" ({100.0 * (e_j - measured_j) / measured_j:+.1f} %)" if measured_j else ""

    first = ranges[0]
    how = "physics-only, no history" if first.physics_only else "learned from the history"
    out = [f"/biro/range ({len(ranges)} messages, {how}): at {100 * first.fraction:.0f} % of the route "
           f"{first.total_energy_j / 3600:.1f} Wh [{first.total_p05_j / 3600:.1f}, {first.total_p95_j / 3600:.1f}]"
           f"{err(first.total_energy_j)}"]
    for f in CHECKPOINTS:
        if frac[-1] >= f:
            r = ranges[int(np.searchsorted(frac, f))]
            out.append(f"  at {100 * f:.0f} %: {r.total_energy_j / 3600:.1f} Wh [{r.total_p05_j / 3600:.1f}, "
                       f"{r.total_p95_j / 3600:.1f}]{err(r.total_energy_j)}, remaining "
                       f"{r.remaining_energy_j / 3600:.1f} Wh, range {r.range_m / 1000:.0f} km")
    if measured_j:
        out.append(f"  measured {measured_j / 3600:.1f} Wh")
    return out


def eco_saving(ride_csv: Path, out_json: Path) -> None:
    """`biro mpc --cycle ride.csv --mode eco --horizon 10` (the same closed loop: eco MPC and PID on the virtual
    car of the ride's profile) with the mpc node's planner settings, and no wall-time budget: offline, the
    saving must not depend on how busy the machine is (a late solve would fall back to the last plan)."""
    from biro_core.commands.simulate import build_virtual_car
    from biro_core.cycles import load_cycle
    from biro_core.mpc.advisor import ADVICE_BISECTIONS, ADVICE_SEARCH
    from biro_core.mpc.closedloop import LoopSettings, run_loop, summary
    from biro_core.mpc.eco import EcoSettings
    from biro_core.readers import load_ride

    plant = build_virtual_car(load_ride(ride_csv).vehicle or "biro", [], [])
    settings = LoopSettings(mode="eco", horizon_s=ADVICE_HORIZON_S, budget_s=OFFLINE_BUDGET_S,
                            eco=EcoSettings(bisections=ADVICE_BISECTIONS, search=ADVICE_SEARCH))  # the node's planner
    loop = run_loop(load_cycle(str(ride_csv)), plant, settings)
    out_json.write_text(json.dumps(summary(loop)) + "\n", encoding="utf-8")


def start_saving_run(log: Path, run_dir: Path) -> tuple[subprocess.Popen, Path] | None:
    """Start `eco_saving` on the ride's own speed in a background process, niced: it runs while the graph
    replays and must not take the graph's CPU."""
    from biro_core.readers import load_ride
    from biro_core.telemetry import write_telemetry

    run_dir.mkdir(parents=True, exist_ok=True)
    ride_csv, out = run_dir / "ride.csv", run_dir / "mpc_eco.json"
    write_telemetry(ride_csv, load_ride(log))
    cmd = [sys.executable, "-m", "biro_bringup.demo", "--eco-saving", str(ride_csv), str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: os.nice(SAVING_NICE))
    return proc, out


def saving_lines(job: tuple[subprocess.Popen, Path] | None) -> list[str]:
    if job is None:
        return []
    proc, out = job
    _stdout, err = proc.communicate()
    if proc.returncode != 0 or not out.is_file():
        return [f"eco saving on this ride not computed: biro mpc exited {proc.returncode}: {err.strip()[-300:]}"]
    r = json.loads(out.read_text())
    pid = r["pid"]
    saved = pid["battery_energy_wh"] - r["battery_energy_wh"]
    return [f"following the eco advice on this ride (biro mpc --cycle ride.csv --mode eco, horizon "
            f"{r['horizon_s']:g} s, +/-{r['band_kmh']:g} km/h around the ride's own speed, on the virtual car): "
            f"{r['battery_energy_wh']:.1f} Wh instead of {pid['battery_energy_wh']:.1f} Wh driving the ride's speed: "
            f"{saved:.1f} Wh saved ({r['saving_vs_pid_pct']:.1f} %), {r['band_violation_s']:.1f} s outside the band, "
            f"stops within {r['max_stop_error_m']:.2f} m, {r['failed_steps']} of {r['steps']} steps fell back"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="biro-demo", description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(DEFAULT_LOG), help="candump log or bag to replay")
    ap.add_argument("--route", default=str(DEFAULT_ROUTE),
                    help="route file of the ride (contract §8; '' = none: no advice, no range)")
    ap.add_argument("--rate", type=float, default=10.0, help="replay speed, x real time")
    ap.add_argument("--out", default="out/demo", help="folder for the recorded bags")
    ap.add_argument("--view", action="store_true", help="also start the live view server (docs/view.md)")
    ap.add_argument("--eco-saving", nargs=2, metavar=("RIDE.csv", "OUT.json"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.eco_saving:  # the background part of the demo (start_saving_run)
        eco_saving(Path(args.eco_saving[0]), Path(args.eco_saving[1]))
        return 0
    try:
        log = Path(args.log)
        if not log.exists():
            raise BiroInputError(f"{log}: sample ride not found (regenerate it with `make sample`)")
        run_dir = Path(args.out) / time.strftime("run_%Y%m%dT%H%M%S", time.gmtime())
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        os.environ.setdefault("ROS_LOG_DIR", str((run_dir / "log").resolve()))
        from biro_bringup.launcher import launch

        route = Path(args.route) if args.route else None
        if route is not None and not route.is_file():
            raise BiroInputError(f"{route}: route file not found (make it with `.venv/bin/python "
                                 "bags/make_sample_route.py`)")
        print(f"[demo] replaying {log} through the graph at {args.rate:g}x"
              + (f" on the route {route}" if route else "") + f", recording under {run_dir}", flush=True)
        t0 = time.monotonic()
        job = start_saving_run(log, run_dir) if route is not None else None
        try:  # this run's state only
            code = launch(replay=log, rate=args.rate, record=run_dir, state_dir=run_dir, route=route, view=args.view)
        except BaseException:
            if job is not None:
                job[0].kill()
            raise
        took = time.monotonic() - t0
        bags = sorted(p for p in run_dir.glob("ride_*") if (p / "metadata.yaml").is_file())
        if code != 0 or not bags:
            print(f"[demo] the graph ended with exit code {code}; bags: {len(bags)}", file=sys.stderr)
            return code or 1
        extra = saving_lines(job)
        print(f"\n=== demo summary (graph {took:.1f} s wall, {time.monotonic() - t0:.1f} s in all) ===")
        for bag in bags:
            for line in summarize(bag):
                print(line)
        for line in extra:
            print(line)
        print("live view: add --view to `biro launch` (make demo DEMO_VIEW=1) and open Foxglove -> "
              "Open connection -> ws://127.0.0.1:8765, layout src/biro_bringup/config/foxglove-layout.json "
              "(the same layout opens the recorded bag: out/demo/run_*/ride_*/*.mcap); docs/view.md")
        return 0
    except BiroInputError as exc:
        print(f"biro demo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
