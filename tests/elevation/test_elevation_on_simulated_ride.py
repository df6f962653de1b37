"""Integration: the fusion on a ride of `biro simulate` (another engineer's car and sensor models).

The simulator writes the true road as `elevation_m` and its own BME280/GNSS noise: an
independent check of the barometer path, with the truth slope taken from that road profile.
"""

from __future__ import annotations

import numpy as np

from biro_core.cli import main
from biro_core.telemetry import read_telemetry
from biro_elevation.fusion import fuse_ride


def test_fusion_on_simulated_paper_route(tmp_path):
    out = tmp_path / "sim.csv"
    assert main(["simulate", "--cycle", "paper-route", "--seed", "3", "--csv", str(out)]) == 0
    c = read_telemetry(out).columns
    road = c["elevation_m"]
    cols = {k: v for k, v in c.items() if k != "elevation_m"}  # barometer + GNSS only
    r = fuse_ride(cols, None)
    assert r.sources[0] == "barometer"
    d = r.distance_m
    moving = c["speed_mps"] > 0.5
    grid = np.arange(0.0, d[-1], 1.0)
    o = np.argsort(d[moving])
    truth = np.interp(d, grid, np.gradient(np.interp(grid, d[moving][o], road[moving][o]), grid))
    err = (r.slope - truth)[moving]
    rmse = float(np.sqrt(np.mean(err**2)))
    cover = float(np.mean(np.abs(err) <= r.slope_std[moving]))
    print(
        f"simulated paper route: slope RMSE {rmse:.4f} (true slope RMS {np.sqrt(np.mean(truth[moving] ** 2)):.4f}), "
        f"{100 * cover:.0f} % within ±1σ"
    )
    assert rmse < 0.004
    assert 0.55 <= cover <= 0.85
    climb = np.sum(np.clip(np.diff(r.altitude_m), 0, None))
    true_climb = np.sum(np.clip(np.diff(road), 0, None))
    assert abs(climb - true_climb) < 0.15 * true_climb
