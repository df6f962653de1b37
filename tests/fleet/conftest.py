"""Shared fleet for the `biro fleet` tests: one local Dask cluster and one synthetic fleet per session.

The CI fleet is 6 cars × 10 rides with 4 planted faults, one of each kind (heater, +20 % C_r, +30 % R_i,
60 kg), and 2 clean cars: it keeps every fault kind and stays inside the test budget on 2 shared cores.
The 30 × 20 fleet of the issue (6 faults, 24 clean cars) runs in `test_fleet_full.py` with
BIRO_FLEET_FULL=1, and in bench/bench_fleet.py --full.

`analysed_fleet` runs the analysis twice: first with the last ride of 5 cars held back, then with them
added, so the second run must compute exactly those 5 (the re-run test) and gives the full result the
detection, table and report tests check.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from biro_fleet import demo, engine
from biro_fleet.cli import FleetResult, analyse_fleet

CARS, RIDES, FAULTS, SEED = 6, 10, 4, 3
HELD_BACK = 5


@pytest.fixture(scope="session")
def fleet_client():
    client = engine.open_client(None, 2)
    yield client
    engine.close_client(client)


@pytest.fixture(scope="session")
def small_fleet(tmp_path_factory: pytest.TempPathFactory, fleet_client) -> Path:
    root = tmp_path_factory.mktemp("fleet") / "rides"
    plans = demo.plan_fleet(CARS, RIDES, FAULTS, SEED)
    for fut in [fleet_client.submit(demo.write_car, p, str(root), pure=False) for p in plans]:
        fut.result()
    demo.write_truth(plans, root)
    return root


@dataclass
class TwoRuns:
    first: FleetResult
    second: FleetResult
    held_back: list[Path]
    rides_dir: Path
    cars: int = CARS
    rides: int = RIDES


@pytest.fixture(scope="session")
def analysed_fleet(small_fleet: Path, fleet_client, tmp_path_factory: pytest.TempPathFactory) -> TwoRuns:
    out = tmp_path_factory.mktemp("fleet-out")
    hold = tmp_path_factory.mktemp("held-back")
    cars = sorted(p for p in small_fleet.iterdir() if p.is_dir())[:HELD_BACK]
    held = []
    for car in cars:
        last = sorted(car.glob("*.csv"))[-1]
        dest = hold / car.name / last.name
        dest.parent.mkdir(parents=True)
        shutil.move(last, dest)
        held.append(last)
    first = analyse_fleet([small_fleet], out, client=fleet_client, progress=False)
    for car in cars:
        for f in (hold / car.name).iterdir():
            shutil.move(f, car / f.name)
    second = analyse_fleet([small_fleet], out, client=fleet_client, progress=False)
    return TwoRuns(first, second, held, small_fleet)
