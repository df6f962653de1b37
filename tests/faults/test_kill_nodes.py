"""Fault injection in CI (issue 13 item 1): one replayed ride, kill -9 of the elevation node, then
the recorder, then the dynamics and elevation nodes at once, each at a seeded random moment. The
full matrix (every node in turn, pairs, a corrupted saved state) is bench/fault_table.py; this is
its --quick scenario (~60 s on a loaded 2-core machine).

Checked against independent truth: the ride's battery energy integrated from the log's own BMS
frames. Every killed node is restarted and its output flows again; the dynamics node resumes its
counters after the sanity check; every bag reads to its end and exports; every restart is a hand-over
to the node's warm standby (biro_bringup.launcher); the energy the dynamics
node missed while down is a reported gap, and measured + gap = the ride's total (nothing lost
silently, nothing counted twice, also when this process sees the restarted node's first estimates
late); the bags' energy + the recorder's gap = the log's.
"""

from __future__ import annotations

import math
import random
import re
from pathlib import Path

import pytest
from benchload import load_bench

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _bench():
    return load_bench("fault_table")


@pytest.mark.timeout(300)
def test_kill_9_one_by_one_then_two_at_once(tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    ft = _bench()
    log = ft.make_ride_log(tmp_path, 100.0)
    t_bus, _p = ft.battery_series(log)
    [(name, faults)] = ft.scenarios(random.Random(13), float(t_bus[-1] - t_bus[0]), quick=True)
    # deaf_s: this process ignores /biro/energy for 2 s after the dynamics kill, as when its reader matches
    # the restarted node's new writer late (the whole-suite failure of 2026-12-24: 3.7 Wh counted twice), so
    # every run checks that the gap ends where the node counted again, not at the first estimate seen
    run = ft.run_scenario(log, faults, tmp_path / "run", rate=3.0, name=name, deaf_s=2.0)
    print("\n" + ft.format_table(run.rows))
    assert run.launcher_rc == 0, run.output[-3000:]
    killed = [n for f in faults for n in f.nodes]
    assert [r.node for r in run.rows] == killed
    assert run.output.count("was killed by SIGKILL; restarting in") == len(killed)
    # each handed over to its warm standby (imports done: a restart is the node's ROS set-up), a node's
    # first death in the window at once, its second after the back-off
    assert run.output.count("was killed by SIGKILL; restarting in 0 s") == len(set(killed)), run.output[-3000:]
    assert len(re.findall(r"restarted \w+ \(pid \d+, warm standby\)", run.output)) == len(killed), run.output[-3000:]
    for r in run.rows:
        assert math.isfinite(r.restarted_s), f"{r.node} never came back: {run.output[-2000:]}"
        assert r.bag_readable == "yes", r.bag_readable
    dyn = next(r for r in run.rows if r.node == "dynamics")
    assert dyn.state.startswith("yes: resumed"), dyn.state
    assert dyn.gap_wh > 0.0  # the node was down while the car drove: that energy is a gap ...
    # ... it counted nothing it had not seen (driven before its kill) ...
    assert dyn.counted_before_kill_wh <= 0.05 + 0.01 * abs(dyn.counted_early_wh), dyn.note
    # ... and measured + gap is the ride's total: not lost silently, not counted twice (the gap ends where
    # the restarted node counted again, not at the first estimate this process saw: bench dynamics_gap)
    assert run.accounted_wh == pytest.approx(run.total_wh, abs=run.tolerance_wh)
    assert run.measured_wh < run.total_wh - 0.5 * dyn.gap_wh
    rec = next(r for r in run.rows if r.node == "recorder")
    assert rec.gap_wh > 0.0 and len(run.bags) == 2
    assert run.bag_accounted_wh == pytest.approx(run.bag_total_wh, rel=0.01)
