"""The issue's fleet: 30 cars × 20 rides, 6 planted faults, 24 clean cars (BIRO_FLEET_FULL=1; a few minutes on
2 cores, so not in CI: the CI fleet of conftest.py has every fault kind; bench/bench_fleet.py --full prints it)."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from biro_fleet.cli import analyse_fleet
from biro_fleet.demo import EXPECTED_EFFECT

pytestmark = pytest.mark.skipif(not os.environ.get("BIRO_FLEET_FULL"),
                                reason="the 30 × 20 fleet takes minutes: set BIRO_FLEET_FULL=1 to run it")


def test_30_cars_20_rides_6_faults(tmp_path: Path, fleet_client) -> None:
    res = analyse_fleet([], tmp_path / "out", client=fleet_client, demo_cars=30, demo_rides=20, demo_faults=6,
                        progress=False)
    s = res.scored
    assert s["planted"] == 6 and s["clean"] == 24
    assert len(s["found"]) == 6 and not s["missed"], s["missed"]
    assert all(abs(f["rides_off"]) <= 2 for f in s["found"])
    assert len(s["false_flags"]) <= 1, s["false_flags"]
    assert not s["wrong_kind"], s["wrong_kind"]
    assert {f["fault"] for f in s["found"]} == set(EXPECTED_EFFECT)
    vehicles = pq.read_table(tmp_path / "out" / "vehicles.parquet").to_pylist()
    assert sum(v["flagged"] for v in vehicles) <= 7
    html = (tmp_path / "out" / "report.html").read_text()
    assert "6 of 6 planted faults found" in html
