"""End to end: simulated ride -> candump log -> biro launch (real CAN bridge + recorder) -> bag ->
biro export, compared with the simulator's own CSV; then the bag replayed through the player."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from biro_bringup.launcher import CONFIG_DIR, module_available
from biro_core.telemetry import read_telemetry

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _biro(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "biro_core.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def _graph(tmp: Path) -> Path:
    """Bridge, recorder and player only: this test checks the plumbing, not others' nodes."""
    g = yaml.safe_load((CONFIG_DIR / "graph.yaml").read_text())
    g["nodes"] = [n for n in g["nodes"] if n["name"] in ("can_bridge", "recorder", "bag_player")]
    for n in g["nodes"]:
        n["params"] = str((CONFIG_DIR / n["params"]).resolve())
    p = tmp / "graph.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


@pytest.mark.timeout(300)
def test_log_replay_record_export_and_bag_replay(tmp_path: Path) -> None:
    if not module_available("biro_can_bridge.node"):
        pytest.skip("biro_can_bridge.node not installed yet")
    sim_csv, log = tmp_path / "sim.csv", tmp_path / "sim.log"
    r = _biro("simulate", "--cycle", "ece15", "--noise", "none", "--crew-mass", "150", "--csv", str(sim_csv),
              "--can", str(log))
    assert r.returncode == 0, r.stderr
    graph = _graph(tmp_path)
    r = _biro("launch", "--graph", str(graph), "--replay", str(log), "--rate", "20", "--record", str(tmp_path / "rec"))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    bags = sorted(p.parent for p in (tmp_path / "rec").glob("*/metadata.yaml"))
    assert len(bags) == 1, r.stdout[-2000:]
    r = _biro("export", str(bags[0]), "--csv", str(tmp_path / "exp.csv"))
    assert r.returncode == 0, r.stderr
    sim, exp = read_telemetry(sim_csv), read_telemetry(tmp_path / "exp.csv")
    assert not exp.issues
    assert exp.meta["crew_mass_kg"] == "150"
    # The whole ride arrived: 50 Hz rows over the simulated duration (no loss at 20x).
    assert exp.duration_s == pytest.approx(sim.duration_s, abs=0.2)
    assert len(exp) == pytest.approx(50 * sim.duration_s, rel=0.01)
    # Same signals as the simulator wrote (CAN quantization: 0.01 V, 0.1 A, speed ~0.01 m/s).
    t_sim = sim.columns["t_s"] - sim.columns["t_s"][0]
    t_exp = exp.columns["t_s"] + (exp.columns["t_s"][0] - 0.0)
    for col, tol in (("speed_mps", 0.05), ("battery_voltage_v", 0.05), ("battery_current_a", 0.6)):
        want = np.interp(t_exp, t_sim, sim.columns[col])
        err = np.abs(exp.columns[col] - want)
        assert np.percentile(err, 95) < tol, (col, float(np.percentile(err, 95)))
    # The recorded bag replayed through the player and recorded again: same motor messages.
    r = _biro("launch", "--graph", str(graph), "--replay", str(bags[0]), "--rate", "20", "--record",
              str(tmp_path / "rec2"))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    bags2 = sorted(p.parent for p in (tmp_path / "rec2").glob("*/metadata.yaml"))
    assert len(bags2) == 1
    from biro_bringup.bagio import read_messages

    def motor(bag: Path) -> list[tuple[int, float]]:
        return [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.vehicle_speed_mps)
                for _, _, _, m in read_messages(bag, topics=["/biro/motor"])]

    first, second = motor(bags[0]), motor(bags2[0])
    assert len(first) > 1000 and second == first
