"""Record -> diagnose, the workflow the project exists for: a ride with a hidden 150 W load, replayed
through the node graph and recorded as a bag, is diagnosed like its CSV.

The ride comes from `biro simulate --effect aux_load:power_w=150` (the telemetry CSV and the CAN log of
the same ride); `biro launch --replay LOG --record DIR` decodes the log in the CAN bridge, publishes
the graph's topics and records them; `biro diagnose` then reads the bag through the registered bag
reader (its directory; its .mcap gives the very same ride). The graph is the nodes whose output the diagnosis reads:
the bridge (motor, battery, GNSS, pressure, temperature), the elevation node (altitude and slope,
exported with the ride) and the recorder; the dynamics node's /biro/energy is not read, and at 20x it
took a core the others needed (its own energies are tests/e2e's). Independent truth: the load hidden
in the ride (150 W), which the profile's model does not have, must be the top candidate in both,
fitted near 150 W, with the energy error before and after it within 1 percentage point of the CSV's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from biro_bringup.launcher import CONFIG_DIR
from biro_core.cli import main
from biro_core.ride import load_ride

pytestmark = [pytest.mark.ros, pytest.mark.slow]
HIDDEN_W = 150.0


def _graph(tmp: Path) -> Path:
    """graph.yaml with the bridge, the elevation node and the recorder only."""
    g = yaml.safe_load((CONFIG_DIR / "graph.yaml").read_text())
    g["nodes"] = [n for n in g["nodes"] if n["name"] in ("can_bridge", "elevation", "recorder")]
    assert len(g["nodes"]) == 3, g["nodes"]
    for n in g["nodes"]:
        n["params"] = str((CONFIG_DIR / n["params"]).resolve())
    p = tmp / "graph.yaml"
    p.write_text(yaml.safe_dump(g))
    return p


def _diagnose(ride: Path, out: Path) -> dict:
    assert main(["diagnose", str(ride), "--json", str(out)]) == 0
    return json.loads(out.read_text())


@pytest.mark.timeout(600)
def test_a_recorded_bag_is_diagnosed_like_its_csv(tmp_path: Path) -> None:
    csv, log = tmp_path / "r.csv", tmp_path / "r.log"
    assert main(["simulate", "--cycle", "paper-route", "--effect", f"aux_load:power_w={HIDDEN_W:g}",
                 "--csv", str(csv), "--can", str(log)]) == 0
    res = subprocess.run([sys.executable, "-m", "biro_core.cli", "launch", "--graph", str(_graph(tmp_path)),
                          "--replay", str(log), "--rate", "20", "--record", str(tmp_path / "rides")],
                         capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    bags = sorted(p.parent for p in (tmp_path / "rides").glob("*/metadata.yaml"))
    assert len(bags) == 1, bags  # one ride, not split
    mcaps = sorted(bags[0].glob("*.mcap"))
    assert len(mcaps) == 1

    # the directory and its .mcap are the same bag: every command opens a ride through load_ride, and both
    # give the very same ride, so the .mcap's diagnosis is the directory's (diagnosing the 50 Hz bag ride a
    # second time cost ~20 s on a loaded machine; opening a bag by its .mcap: test_bringup_export.py)
    by_dir, by_mcap = load_ride(bags[0]), load_ride(mcaps[0])
    assert by_dir.meta == by_mcap.meta and by_dir.columns.keys() == by_mcap.columns.keys()
    for col, values in by_dir.columns.items():
        np.testing.assert_array_equal(values, by_mcap.columns[col], err_msg=col)
    runs = {"csv": _diagnose(csv, tmp_path / "csv.json"),
            "bag": _diagnose(bags[0], tmp_path / "bag.json")}
    ref = runs["csv"]
    for name, d in runs.items():
        top = d["candidates"][0]
        assert (top["effect"], top["significant"]) == ("aux_load", True), (name, top)
        assert top["params"]["power_w"] == pytest.approx(HIDDEN_W, abs=10.0), name
        assert d["fit"]["energy_error_pct"] == pytest.approx(ref["fit"]["energy_error_pct"], abs=1.0), name
        assert top["energy_error_pct_after"] == pytest.approx(ref["candidates"][0]["energy_error_pct_after"],
                                                              abs=1.0), name
        assert d["ride"]["duration_s"] == pytest.approx(ref["ride"]["duration_s"], abs=1.0), name
    # without the load the model misses its energy: the diagnosis has something to find
    assert ref["fit"]["energy_error_pct"] < -5.0
    print({n: (d["fit"]["energy_error_pct"], d["candidates"][0]["params"]["power_w"],
               d["candidates"][0]["energy_error_pct_after"]) for n, d in runs.items()})
