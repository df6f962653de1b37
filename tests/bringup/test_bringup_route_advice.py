"""`biro launch --route`: the mpc and predictor nodes join the graph; advice and range are recorded.

A ride simulated on ECE-15, its route taken from the ride itself (`routefile.route_from_ride`, stop
lines where the ride stood), replayed through the graph at 5x with --route and --record. Independent
truth: the ride's own duration (bus time); the contract's §7 asks for advice at >= 5 Hz of bus time
whenever a route is given, and for none without one. §8: /biro/range once a second, agreeing with
`biro predict --ride` on the same ride (the CAN log the graph replays) at its checkpoints.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from biro_core.cli import main

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def replayed(ece15_graph) -> tuple[Path, Path, Path, float]:
    """ECE-15 simulated, its route from the ride, replayed at 5x with --route and --record, the launch shared
    with tests/e2e (tests/conftest.py: ece15_graph; the 10x throughput of the mpc node is
    bench/bench_mpc_node.py's figure, not a test's): (bag, route, log, the ride's bus seconds)."""
    assert "started mpc" in ece15_graph.output and "started predictor" in ece15_graph.output
    return ece15_graph.bag, ece15_graph.route, ece15_graph.log, ece15_graph.ride_s


@pytest.mark.timeout(300)
def test_launch_with_a_route_records_advice_at_5_hz_of_bus_time(replayed) -> None:
    bag, _route, _log, ride_s = replayed
    with AnyReader([bag]) as reader:  # rosbags itself, not the project's reader
        advice = [c for c in reader.connections if c.topic == "/biro/advice"]
        assert advice and advice[0].msgtype == "biro_interfaces/msg/Advice"
        n = sum(1 for _ in reader.messages(connections=advice))
    rate_hz = n / ride_s
    print(f"advice: {n} messages over {ride_s:.0f} s of bus time = {rate_hz:.2f} Hz")
    assert rate_hz >= 4.75  # 5 Hz, less the node's start-up second


# The node's residual is the dynamics node's live one (the same Model.point pipeline as prepare_ride, on its
# 10 Hz /biro/energy instead of the log's 50 Hz samples, one 1 s smoothing half-window late, with the elevation
# node's live slope), the CLI's the offline one on the ride cut at the checkpoint: the window means differ by
# the subsampling, the slope and the cut's edge. Measured (ECE-15 at 5x): within 0.84 % (the p05 at 10 %, when
# four 15 s windows make the whole online part), 0.1-0.5 % elsewhere; the tolerance is 2 %: a lost window moves
# the 10 % checkpoint by more, and the interval is ±40 % wide there (tests/predictor/test_replay_agreement.py
# pins the live path without the graph to 0.5 %).
AGREEMENT_REL = 0.02


@pytest.mark.timeout(300)
def test_range_once_a_second_agrees_with_biro_predict_ride(replayed, tmp_path: Path) -> None:
    from biro_bringup.bagio import read_messages

    bag, route, log, ride_s = replayed

    ranges = [msg for _topic, _type, _t, msg in read_messages(bag, topics=["/biro/range"])]
    motor = [msg for _topic, _type, _t, msg in read_messages(bag, topics=["/biro/motor"])]
    stamps = np.array([r.header.stamp.sec + 1e-9 * r.header.stamp.nanosec for r in ranges])
    t0, t1 = (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in (motor[0], motor[-1]))
    print(f"range: {len(ranges)} messages over {ride_s:.0f} s of bus time, from {stamps[0] - t0:.1f} s to "
          f"{t1 - stamps[-1]:.1f} s before the end")
    # once a second of bus time from its first message to the end of the ride; the first may wait for the
    # graph's start-up (a few seconds of bus time at 5x on a loaded machine: the predictor needs the dynamics
    # node's first estimates)
    assert stamps[0] - t0 <= 15.0
    assert t1 - stamps[-1] <= 2.0
    assert len(ranges) >= (stamps[-1] - stamps[0]) - 1.0
    assert np.all(np.diff(stamps) <= 2.5), np.diff(stamps).max()
    out = tmp_path / "predict.json"
    assert main(["predict", "--route", str(route), "--ride", str(log), "--json", str(out)]) == 0
    cli = json.loads(out.read_text())
    frac = np.array([r.fraction for r in ranges])
    assert np.all(np.diff(frac) >= 0)
    for cp in cli["online"]:
        f = cp["fraction"]
        node = {k: float(np.interp(f, frac, [getattr(r, k) for r in ranges]) / 3600.0)
                for k in ("total_energy_j", "total_p05_j", "total_p95_j")}
        print(f"at {f:.2f}: node {node['total_energy_j']:.2f} [{node['total_p05_j']:.2f}, "
              f"{node['total_p95_j']:.2f}] Wh, biro predict {cp['energy_wh']} [{cp['p05_wh']}, {cp['p95_wh']}] Wh")
        for key, ref in (("total_energy_j", "energy_wh"), ("total_p05_j", "p05_wh"), ("total_p95_j", "p95_wh")):
            assert node[key] == pytest.approx(cp[ref], rel=AGREEMENT_REL), (f, key)
