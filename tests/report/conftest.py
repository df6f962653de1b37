"""Shared rides for the report tests: the paper route with a hidden 150 W auxiliary load.

Simulated once per session (the diagnosis takes a few seconds): `hidden_aux_csv` is the ride as the
car would log it (default sensor noise), `diag_plain` its diagnosis with the default model and
`diag_added` with `--add aux_load` (the load fitted on the ride)."""

from __future__ import annotations

from pathlib import Path

import pytest

from biro_core.commands.simulate import simulated_ride
from biro_core.diagnose import diagnose
from biro_core.model import Model
from biro_core.ride import load_ride, prepare_ride
from biro_core.telemetry import write_telemetry

HIDDEN_AUX_W = 150.0


@pytest.fixture(scope="session")
def hidden_aux_w() -> float:
    """The auxiliary load hidden in the virtual car, W (what the diagnosis must find)."""
    return HIDDEN_AUX_W


@pytest.fixture(scope="session")
def hidden_aux_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tel, _sim, _car = simulated_ride("paper-route", [f"aux_load:power_w={HIDDEN_AUX_W:g}"], seed=3)
    path = tmp_path_factory.mktemp("report") / "aux150.csv"
    write_telemetry(path, tel)
    return path


def _diagnose(path: Path, add: list[tuple[str, dict]] | None = None):
    tel = load_ride(path)
    model = Model("biro")
    return diagnose(prepare_ride(tel, model.profile), model, add)


@pytest.fixture(scope="session")
def diag_plain(hidden_aux_csv: Path):
    return _diagnose(hidden_aux_csv)


@pytest.fixture(scope="session")
def diag_added(hidden_aux_csv: Path):
    return _diagnose(hidden_aux_csv, [("aux_load", {})])
