"""`biro launch --route`: the mpc node joins the graph and its advice is recorded with the ride.

A ride simulated on ECE-15, its route taken from the ride itself (`routefile.route_from_ride`, stop
lines where the ride stood), replayed through the graph at 10x with --route and --record. Independent
truth: the ride's own duration (bus time); the contract's §7 asks for advice at >= 5 Hz of bus time
whenever a route is given, and for none without one.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from biro_core.cli import main
from biro_core.readers import load_ride
from biro_core.routefile import route_from_ride, write_route

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.timeout(300)
def test_launch_with_a_route_records_advice_at_5_hz_of_bus_time(tmp_path: Path) -> None:
    csv, log, route = tmp_path / "r.csv", tmp_path / "r.log", tmp_path / "route.csv"
    assert main(["simulate", "--cycle", "ece15", "--csv", str(csv), "--can", str(log)]) == 0
    write_route(route, route_from_ride(load_ride(csv), stops=True))
    res = subprocess.run([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(log), "--rate", "10",
                          "--route", str(route), "--record", str(tmp_path / "rides")],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "started mpc" in res.stdout + res.stderr
    bags = sorted(p.parent for p in (tmp_path / "rides").glob("*/metadata.yaml"))
    assert len(bags) == 1, bags
    with AnyReader([bags[0]]) as reader:  # rosbags itself, not the project's reader
        advice = [c for c in reader.connections if c.topic == "/biro/advice"]
        assert advice and advice[0].msgtype == "biro_interfaces/msg/Advice"
        n = sum(1 for _ in reader.messages(connections=advice))
    ride_s = float(load_ride(csv).columns["t_s"][-1])
    rate_hz = n / ride_s
    print(f"advice: {n} messages over {ride_s:.0f} s of bus time = {rate_hz:.2f} Hz")
    assert rate_hz >= 4.75  # 5 Hz, less the node's start-up second
