"""Two graphs in one ROS domain under two namespaces (issue 15 item 2, contract §6 --namespace):
each replays its own ride, records it, and `biro export` of each bag gives that ride only."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_bringup_export import make_bag

from biro_core.cli import main
from biro_core.telemetry import read_telemetry

pytestmark = pytest.mark.ros

CARS = {"car1": (1001, 0.5), "car2": (2002, 1.5)}  # namespace -> (rental id, speed scale)
# At 1x: the dynamics node needs ~3 ms of CPU per message here (biro_core.live), two graphs share 2 cores.


@pytest.mark.timeout(180)
def test_two_namespaced_replays_in_one_domain_record_and_export_their_own_ride(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs, sources = {}, {}
    for ns, (rental, scale) in CARS.items():
        bag = sources[ns] = make_bag(tmp_path / f"src_{ns}", seconds=8.0, rental_id=rental, speed_scale=scale)
        procs[ns] = subprocess.Popen(
            [sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(bag), "--rate", "1", "--namespace", ns,
             "--record", str(tmp_path / f"rides_{ns}")], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
    outs = {}
    try:
        for ns, p in procs.items():
            outs[ns], _ = p.communicate(timeout=150)
            assert p.returncode == 0, outs[ns]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate(timeout=10)
    for ns, (rental, _scale) in CARS.items():
        assert f"namespace /{ns}" in outs[ns]
        bags = sorted((tmp_path / f"rides_{ns}").glob("ride_*"))
        assert len(bags) == 1, (ns, bags, outs[ns])
        topics = (bags[0] / "metadata.yaml").read_text()
        assert f"/{ns}/biro/motor" in topics and f"/{ns}/biro/energy" in topics, topics
        other = next(o for o in CARS if o != ns)
        assert f"/{other}/biro/" not in topics  # the other graph's ride topics are not recorded here
        csv = tmp_path / f"{ns}.csv"
        assert main(["export", str(bags[0]), "--csv", str(csv)]) == 0
        tel = read_telemetry(csv)
        assert tel.meta["ride_id"] == str(rental)
        src = source_speeds(sources[ns], tmp_path / f"src_{ns}.csv")
        assert read_telemetry(tmp_path / f"src_{ns}.csv").meta["ride_id"] == str(rental)
        speed = tel.columns["speed_mps"]
        assert len(speed) >= 0.9 * len(src), ns
        assert float(np.mean(speed)) == pytest.approx(float(np.mean(src)), rel=0.05), ns


def source_speeds(bag: Path, csv: Path) -> np.ndarray:
    """The speeds of the source ride itself, exported straight from the bag the graph replayed (the truth
    for each car; `biro export` in this process: a Python start-up less per car)."""
    assert main(["export", str(bag), "--csv", str(csv)]) == 0
    return read_telemetry(csv).columns["speed_mps"]
