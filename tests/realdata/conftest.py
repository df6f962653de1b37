"""The real BMW i3 trips (TUM dataset), converted once per session by `biro import --preset tum-bmw-i3`.

Read from ../shared/data or $BIRO_REAL_DATA; every test here skips, naming the variable, when neither
exists. The converted CSVs live in pytest's temporary folder, never in the repository.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml
from i3_trips import START_EFFECTS, START_MODEL, SUMMER, WINTER

from biro_core.importers import import_ride
from biro_core.profile import load_profile
from biro_core.telemetry import write_telemetry

ROOT = Path(__file__).resolve().parents[2]


def _tum() -> Path:
    env = os.environ.get("BIRO_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    if not (base / "bmw_i3_tum").is_dir():
        pytest.skip(f"real data absent: set BIRO_REAL_DATA (looked in {base})")
    return base / "bmw_i3_tum"


@pytest.fixture(scope="session")
def i3_trips(tmp_path_factory) -> Path:
    """Folder with TripXnn.csv (logged heating + A/C as aux_power_w) and TripBnn_noaux.csv (heating hidden)."""
    src = _tum()
    out = tmp_path_factory.mktemp("i3")
    for trip in SUMMER + WINTER:
        write_telemetry(out / f"{trip}.csv", import_ride(src / f"{trip}.csv.gz", "tum-bmw-i3").telemetry)
    for trip in WINTER:
        hidden = import_ride(src / f"{trip}.csv.gz", "tum-bmw-i3", aux=False).telemetry
        write_telemetry(out / f"{trip}_noaux.csv", hidden)
    return out


@pytest.fixture(scope="session")
def start_profile(tmp_path_factory) -> Path:
    data = load_profile("bmw_i3").to_dict()
    data["model"], data["effects"] = list(START_MODEL), json.loads(json.dumps(START_EFFECTS))
    path = tmp_path_factory.mktemp("profiles") / "start.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
    return path
