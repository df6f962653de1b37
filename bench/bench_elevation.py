"""Elevation benchmarks: DEM lookups/s and fusion throughput, each beside a reference, as a ratio.

    .venv/bin/python bench/bench_elevation.py            # needs ../shared/data/dem or $BIRO_REAL_DATA

Short on purpose (a few seconds): the machine is shared.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from biro_elevation.dem import DemSource
from biro_elevation.fusion import fuse_ride
from biro_elevation.online import OnlineElevation
from biro_elevation.virtual import virtual_drive


def data_dir() -> Path:
    env = os.environ.get("BIRO_REAL_DATA")
    for d in ([Path(env)] if env else []) + [Path(__file__).resolve().parents[1].parent / "shared" / "data"]:
        if (d / "dem").is_dir():
            return d / "dem"
    sys.exit("bench_elevation: no DEM tiles; set BIRO_REAL_DATA to the shared data folder")


def naive_lookup(tile, lat: float, lon: float) -> float:
    """The reference: one point at a time in plain Python on the same grid."""
    r = (tile.lat_top - lat) / tile.dlat
    c = (lon - tile.lon_left) / tile.dlon
    r0, c0 = min(int(math.floor(r)), tile.data.shape[0] - 2), min(int(math.floor(c)), tile.data.shape[1] - 2)
    fr, fc = r - r0, c - c0
    d = tile.data
    return float((1 - fr) * ((1 - fc) * d[r0, c0] + fc * d[r0, c0 + 1])
                 + fr * ((1 - fc) * d[r0 + 1, c0] + fc * d[r0 + 1, c0 + 1]))


def row(what: str, value: float, unit: str, ref: float, ref_what: str) -> None:
    print(f"{what:38s} {value:12.0f} {unit:10s} reference {ref:10.0f} ({ref_what}) ratio {value / ref:8.1f}x")


def main() -> int:
    dem = DemSource(data_dir())
    rng = np.random.default_rng(0)
    n = 200_000
    lat = 49.0 + rng.random(n)
    lon = 11.0 + rng.random(n)
    dem.lookup(lat[:10], lon[:10])  # load the tile once
    tile = next(iter(dem._cache.values()))
    t0 = time.perf_counter()
    h = dem.lookup(lat, lon)
    vec = n / (time.perf_counter() - t0)
    m = 20_000
    t0 = time.perf_counter()
    ref = [naive_lookup(tile, a, b) for a, b in zip(lat[:m], lon[:m], strict=True)]
    naive = m / (time.perf_counter() - t0)
    assert np.allclose(h[:m], ref, atol=1e-3)
    row("DEM lookup, vectorized", vec, "points/s", naive, "per-point Python")
    t0 = time.perf_counter()
    cold = DemSource(data_dir())
    cold.lookup(49.5, 11.5)
    label = "DEM tile load (3-arc-second zip, voids)"
    print(f"{label:38s} {1e3 * (time.perf_counter() - t0):12.0f} ms")

    vd = virtual_drive(dem, seed=0)
    k = len(vd.columns["t_s"])
    ride_s = float(vd.columns["t_s"][-1])
    for smooth in (True, False):
        t0 = time.perf_counter()
        fuse_ride(vd.columns, dem, smooth=smooth)
        dt = time.perf_counter() - t0
        row(f"fuse_ride ({'RTS smoother' if smooth else 'forward filter'})", k / dt, "samples/s", 10.0,
            "10 Hz real time")
    c = vd.columns
    on = OnlineElevation(dem=dem)
    slope = np.full(k, np.nan)
    t0 = time.perf_counter()
    for i in range(k):
        t = c["t_s"][i]
        on.on_motor(t, c["speed_mps"][i])
        on.on_temperature(t, c["ambient_temp_c"][i])
        if np.isfinite(c["lat_deg"][i]):
            on.on_gnss(t, c["pdop"][i])
            on.on_fix(t, c["lat_deg"][i], c["lon_deg"][i], c["gnss_alt_m"][i])
        on.on_pressure(t, c["pressure_pa"][i])
        e = on.estimate()
        slope[i] = e.slope if e is not None else np.nan
    dt = time.perf_counter() - t0
    row("online core (node), ride seconds", ride_s / dt, "s/s", 1.0, "real time")
    causal = fuse_ride(vd.columns, dem, smooth=False).slope
    have = np.isfinite(slope)
    diff = float(np.max(np.abs(slope[have] - causal[have])))
    print(f"{'node vs fuse_ride(smooth=False), slope':38s} {diff:12.1e} max |difference| over {int(have.sum())} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
