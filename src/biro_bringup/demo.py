"""`make demo`: the whole graph on the bundled sample ride, no car needed, then a short summary.

Runs `biro launch --replay bags/sample_ride.log.gz --rate R --record out/demo/run_*` (the dynamics
node's state kept in that run folder, never another run's), then reads
the recorded bag: distance, battery energy measured vs modeled, SOC and energy by effect from
the /biro/energy messages of the dynamics node (falling back to /biro/motor and /biro/battery
when no /biro/energy was recorded, and saying so).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from biro_core.errors import BiroInputError
from biro_core.rostime import NS_PER_S

DEFAULT_LOG = Path("bags/sample_ride.log.gz")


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
    if motor is not None and len(motor["t"]) > 1:
        t = motor["t"] / NS_PER_S
        dist = float(np.trapezoid(np.nan_to_num(motor["speed_mps"]), t))
        lines.append(f"duration {t[-1] - t[0]:.1f} s, distance {dist / 1000:.3f} km (from /biro/motor), "
                     f"max speed {np.nanmax(motor['speed_mps']) * 3.6:.1f} km/h")
    if batt is not None and len(batt["t"]) > 1:
        tb = batt["t"] / NS_PER_S
        p = batt["battery_voltage_v"] * batt["battery_current_a"]  # positive discharging
        e_meas = float(np.trapezoid(np.nan_to_num(p), tb))
        soc = batt["soc_pct"]
        soc = soc[~np.isnan(soc)]
        soc_txt = f", SOC {soc[0]:.1f} -> {soc[-1]:.1f} %" if soc.size else ""
        lines.append(f"battery energy measured {e_meas / 3600:.1f} Wh (from /biro/battery){soc_txt}")
    if not energy:
        lines.append("no /biro/energy messages in the bag (dynamics node not running?): no modeled energy")
        return lines
    last = energy[-1]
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
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="biro-demo", description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(DEFAULT_LOG), help="candump log or bag to replay")
    ap.add_argument("--rate", type=float, default=10.0, help="replay speed, x real time")
    ap.add_argument("--out", default="out/demo", help="folder for the recorded bags")
    args = ap.parse_args(argv)
    try:
        log = Path(args.log)
        if not log.exists():
            raise BiroInputError(f"{log}: sample ride not found (regenerate it with `make sample`)")
        run_dir = Path(args.out) / time.strftime("run_%Y%m%dT%H%M%S", time.gmtime())
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        os.environ.setdefault("ROS_LOG_DIR", str((run_dir / "log").resolve()))
        from biro_bringup.launcher import launch

        print(f"[demo] replaying {log} through the graph at {args.rate:g}x, recording under {run_dir}", flush=True)
        t0 = time.monotonic()
        code = launch(replay=log, rate=args.rate, record=run_dir, state_dir=run_dir)  # this run's state only
        took = time.monotonic() - t0
        bags = sorted(p for p in run_dir.glob("ride_*") if (p / "metadata.yaml").is_file())
        if code != 0 or not bags:
            print(f"[demo] the graph ended with exit code {code}; bags: {len(bags)}", file=sys.stderr)
            return code or 1
        print(f"\n=== demo summary ({took:.1f} s wall) ===")
        for bag in bags:
            for line in summarize(bag):
                print(line)
        return 0
    except BiroInputError as exc:
        print(f"biro demo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
