"""Shared cycles and cars for the MPC tests: short, so the whole directory runs in seconds."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.cycles import Cycle
from biro_core.model import Model

KMH = 1.0 / 3.6
ROUTE_TEXT = """# biro-route: 1
# vehicle: biro
# soc_pct: 80
distance_m,elevation_m,lat_deg,lon_deg,speed_limit_mps,stop
0,250,,,8.33,0
150,252,,,8.33,0
300,253,,,8.33,1
450,251,,,6.0,0
600,250,,,6.0,0
"""

MISMATCH = {"extra_mass": {"mass_kg": 20.0}, "rolling": {"c_r": 0.035}, "aero": {"c_a": 0.48}}


def stop_and_go() -> Cycle:
    """Stand 3 s, 0 -> 30 km/h in 8 s, cruise 12 s, brake to a stop in 4 s (≈ 1000 N, beyond regen's
    400 N: friction brakes), stand 6 s, 0 -> 25 km/h in 6 s, cruise 8 s, stop in 5 s, stand 4 s."""
    knots = [(0, 0), (3, 0), (11, 30), (23, 30), (27, 0), (33, 0), (39, 25), (47, 25), (52, 0), (56, 0)]
    t, v = (np.array(x, dtype=float) for x in zip(*knots))
    grid = np.arange(0.0, 56.0 + 1e-9, 0.5)
    return Cycle("stop-and-go", grid, np.interp(grid, t, v) * KMH)


def mismatched_car(model: Model | None = None) -> Model:
    """The paper's plant mismatch (+20 kg, C_r 0.035, C_a 0.48) on the profile's model."""
    car = model or Model("biro")
    for name, values in MISMATCH.items():
        car = car.with_effect(name, values)
    return car


@pytest.fixture(scope="module")
def cycle() -> Cycle:
    return stop_and_go()


@pytest.fixture(scope="module")
def plant() -> Model:
    return mismatched_car()


@pytest.fixture(scope="module")
def route_text() -> str:
    """A 600 m route: 30 km/h, a stop line at 300 m, then 6 m/s; 3 m of climb and back (contract §8)."""
    return ROUTE_TEXT
