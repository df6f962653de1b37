"""The node's filter (online.OnlineElevation, per message) and `biro elevation`'s (fusion.fuse_ride,
per row, smooth=False) run the same `step.FusionStep`: on the same samples they give the same
altitude and slope, every row, faults included (spike, frozen barometer, GNSS jump, poor pDOP)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from elevation_helpers import plane, real_data_dir, write_hgt

from biro_core.atmosphere import ZERO_C_K, pressure_isa
from biro_core.geo import from_local_m
from biro_elevation import fusion as F
from biro_elevation.dem import DemSource
from biro_elevation.online import OnlineElevation
from biro_elevation.virtual import virtual_drive


def replay(cols: dict[str, np.ndarray], dem, absolute: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Each row as the node's topics deliver it (motor, temperature, GNSS status, fix, pressure);
    the node's estimate after each row (NaN before its first)."""
    on = OnlineElevation(dem=dem, absolute=absolute)
    n = len(cols["t_s"])
    slope, alt = np.full(n, np.nan), np.full(n, np.nan)
    nan = np.full(n, np.nan)
    lat, lon = cols.get("lat_deg", nan), cols.get("lon_deg", nan)
    gnss_alt, pdop = cols.get("gnss_alt_m", nan), cols.get("pdop", nan)
    for i, t in enumerate(cols["t_s"].tolist()):
        on.on_motor(t, float(cols["speed_mps"][i]))
        on.on_temperature(t, float(cols["ambient_temp_c"][i]))
        if np.isfinite(pdop[i]):
            on.on_gnss(t, float(pdop[i]))
        if np.isfinite(lat[i]):
            on.on_fix(t, float(lat[i]), float(lon[i]), float(gnss_alt[i]))
        on.on_pressure(t, float(cols["pressure_pa"][i]))
        e = on.estimate()
        if e is not None:
            slope[i], alt[i] = e.slope, e.altitude_m
    return slope, alt


def assert_same(cols, dem, absolute=True):
    off = F.fuse_ride(cols, dem, smooth=False)
    slope, alt = replay(cols, dem, absolute)
    have = np.isfinite(slope)
    assert have.mean() > 0.95
    d_slope = float(np.max(np.abs(slope[have] - off.slope[have])))
    d_alt = float(np.max(np.abs(alt[have] - off.altitude_m[have])))
    print(f"\nnode vs offline causal filter, {have.sum()} rows: max |Δslope| {d_slope:.1e}, |Δaltitude| {d_alt:.1e} m")
    assert d_slope < 1e-9 and d_alt < 1e-9
    return off


def synthetic_ride(seed: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """600 s, 10 Hz, north-east over a tilted-plane tile; 1 Hz GNSS with pDOP-scaled noise; faults:
    a pressure spike, a frozen barometer, 8 s of GNSS multipath 300 m off, a poor-pDOP stretch."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 600.0, 0.1)
    n = len(t)
    v = np.clip(np.minimum(t - 10.0, 600.0 - t) * 0.8, 0.0, 11.0)  # start and end standing
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    lat, lon = from_local_m(s * math.sin(math.radians(50)), s * math.cos(math.radians(50)), 49.5, 11.5)
    h = plane(lat, lon, 49.0, 11.0)
    temp = 12.0 - 0.0065 * (h - h[0])
    p = pressure_isa(h - h[0], temp[0] + ZERO_C_K, 96_000.0) + rng.normal(0, 0.2, n)
    p = np.round(p, 2)
    p[1500] += 800.0  # a spike
    p[3000:3600] = p[3000]  # frozen for 60 s
    fix = np.r_[True, np.diff(np.floor(t)) > 0]
    pdop = np.where(fix, 2.0 + 0.5 * np.sin(t / 50.0), np.nan)
    pdop[(t > 400) & (t < 420) & fix] = 8.5  # poor: altitude refused
    e_m, n_m = rng.normal(0, 2.0, n), rng.normal(0, 2.0, n)
    lat_g, lon_g = from_local_m(e_m, n_m + np.where((t > 200) & (t < 208), 300.0, 0.0), lat, lon)
    cols = {
        "t_s": t,
        "speed_mps": np.round(v, 3),
        "pressure_pa": p,
        "ambient_temp_c": np.round(temp, 2),
        "lat_deg": np.where(fix, lat_g, np.nan),
        "lon_deg": np.where(fix, lon_g, np.nan),
        "gnss_alt_m": np.where(fix, np.round(h + rng.normal(0, 5.0, n), 1), np.nan),
        "pdop": pdop,
    }
    return cols, h


def test_node_equals_offline_on_a_synthetic_ride_with_faults(tmp_path):
    write_hgt(tmp_path, 49, 11)
    dem = DemSource(tmp_path)
    cols, _h = synthetic_ride()
    off = assert_same(cols, dem)
    w = " | ".join(off.warnings)
    for what in ("spike", "frozen", "jump", "altitudes refused"):  # every fault was met, by both
        assert what in w, (what, off.warnings)
    assert off.sources == ["barometer", "dem", "gnss"]


def test_node_equals_offline_barometer_only():
    """No absolute source: the offline fusion pins the barometer offset, the node does when told so."""
    cols, _h = synthetic_ride(seed=1)
    baro = {k: cols[k] for k in ("t_s", "speed_mps", "pressure_pa", "ambient_temp_c")}
    off = assert_same(baro, None, absolute=False)
    assert off.sources == ["barometer"]


def test_node_equals_offline_on_the_virtual_drive():
    d = real_data_dir()
    if d is None or not (d / "dem" / "N49E011.hgt.zip").is_file():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (dem/N49E011.hgt.zip)")
    dem = DemSource(d / "dem")
    vd = virtual_drive(dem, seed=0)
    assert_same(vd.columns, dem)
