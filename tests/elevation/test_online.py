"""The node's pure core: the virtual drive replayed as topic events, health for /diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from elevation_helpers import real_data_dir, write_hgt

from biro_elevation import fusion as F
from biro_elevation.dem import DemSource
from biro_elevation.online import ERROR, OK, WARN, OnlineElevation
from biro_elevation.virtual import virtual_drive


@pytest.fixture(scope="module")
def bayreuth():
    d = real_data_dir()
    if d is None or not (d / "dem" / "N49E011.hgt.zip").is_file():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (dem/N49E011.hgt.zip)")
    return DemSource(d / "dem")


def replay(
    vd,
    dem,
    stop_at: float | None = None,
    freeze=None,
    drop_fix_after: float | None = None,
    profile=None,
    baro: bool = True,
    motor: bool = True,
):
    """Feed the ride's rows as the node's topics would arrive; estimate after each baro sample."""
    c = vd.columns
    on = OnlineElevation(dem=dem, profile=profile)
    est = np.full(len(c["t_s"]), np.nan)
    masks = np.zeros(len(c["t_s"]), int)
    for i, t in enumerate(c["t_s"]):
        if stop_at is not None and t > stop_at:
            break
        if motor:
            on.on_motor(t, c["speed_mps"][i])
        on.on_temperature(t, c["ambient_temp_c"][i])
        if np.isfinite(c["pdop"][i]):
            on.on_gnss(t, c["pdop"][i], c["speed_mps"][i] + 0.05 * np.sin(t))
        if np.isfinite(c["lat_deg"][i]) and not (drop_fix_after is not None and t > drop_fix_after):
            on.on_fix(t, c["lat_deg"][i], c["lon_deg"][i], c["gnss_alt_m"][i])
        p = c["pressure_pa"][i] if freeze is None or not freeze[0] < t < freeze[1] else 95_000.0
        if baro:
            on.on_pressure(t, p)
        e = on.estimate()
        if e is not None:
            est[i] = e.slope
            masks[i] = e.sources
    on.masks = masks
    return on, est


def test_online_core_matches_offline_filter(bayreuth):
    vd = virtual_drive(bayreuth, seed=0)
    on, est = replay(vd, bayreuth)
    moving = vd.columns["speed_mps"] > 0.05
    rmse_on = float(np.sqrt(np.nanmean((est - vd.truth_slope)[moving] ** 2)))
    off = F.fuse_ride(vd.columns, bayreuth, smooth=False)
    rmse_off = float(np.sqrt(np.mean((off.slope - vd.truth_slope)[moving] ** 2)))
    print(f"online core slope RMSE {rmse_on:.4f}, offline causal filter {rmse_off:.4f}")
    assert rmse_on < 1.3 * rmse_off
    e = on.estimate()
    assert e.sources == F.SRC_BARO  # back in the garage: no fix, barometer only
    m = on.masks[moving]
    assert np.mean((m & F.SRC_DEM) > 0) > 0.95 and np.mean((m & F.SRC_BARO) > 0) > 0.99
    assert abs(e.distance_m - vd.truth_distance_m[-1]) < 0.01 * vd.truth_distance_m[-1]
    levels = {h.name: h.level for h in on.health()}
    assert levels["elevation: barometer"] == OK and levels["elevation: dem"] == OK


def test_online_health_reports_losses(tmp_path, bayreuth):
    vd = virtual_drive(bayreuth, seed=0)
    # GNSS lost after 300 s (garage/tunnel); barometer frozen from 500 s
    on, est = replay(vd, bayreuth, stop_at=560.0, freeze=(500.0, 600.0), drop_fix_after=300.0)
    h = {x.name: x for x in on.health()}
    assert h["elevation: gnss"].level == WARN and "no GNSS fix" in h["elevation: gnss"].message
    assert h["elevation: barometer"].level == ERROR and "frozen" in h["elevation: barometer"].message
    assert np.all(np.abs(est[np.isfinite(est)]) < 0.3)  # no cliff
    # a DEM folder without the tile for this area
    write_hgt(tmp_path, 10, 10)
    on2, _ = replay(vd, DemSource(tmp_path), stop_at=200.0)
    h2 = {x.name: x for x in on2.health()}
    assert h2["elevation: dem"].level == WARN and "N49E011" in h2["elevation: dem"].message
    assert on2.estimate().sources & F.SRC_BARO


def test_online_clock_jump_back_resets():
    on = OnlineElevation()
    for i in range(100):
        on.on_motor(100 + i * 0.1, 5.0)
        on.on_pressure(100 + i * 0.1, 98_000.0 - i * 0.5)
    assert on.estimate() is not None
    on.on_pressure(10.0, 98_000.0)  # a new replay started
    assert on.resets == 1 and math.isclose(on.dist, 0.0)
    assert all(h.level != ERROR or "timeout" in h.message for h in on.health(10.0))


def test_online_gnss_jump_refused(bayreuth):
    vd = virtual_drive(bayreuth, seed=0)
    c = dict(vd.columns)
    lat = c["lat_deg"].copy()
    jump = (c["t_s"] > 200) & (c["t_s"] < 206)
    lat[jump] += 400 / 111_195
    c["lat_deg"] = lat
    vd2 = type(vd)(c, vd.truth_altitude_m, vd.truth_slope, vd.truth_distance_m)
    on, est = replay(vd2, bayreuth, stop_at=204.0)
    assert on.counts["track_jumps"] == 1
    h = {x.name: x for x in on.health()}
    assert h["elevation: gnss"].level == WARN and "jumped" in h["elevation: gnss"].message
    _on2, est2 = replay(vd2, bayreuth, stop_at=300.0)
    _on3, clean = replay(vd, bayreuth, stop_at=300.0)
    win = (vd.columns["t_s"] > 195) & (vd.columns["t_s"] < 300)
    err = np.abs(est2 - vd.truth_slope)[win]
    err_clean = np.abs(clean - vd.truth_slope)[win]
    assert err.max() < err_clean.max() + 0.005  # no cliff from the jumped fixes


def test_online_outside_profile_tracked_out_and_back(bayreuth):
    from biro_elevation.sources import ProfileTracker
    from biro_elevation.virtual import route_points

    vd = virtual_drive(bayreuth, seed=0)
    x, lat, lon = route_points()
    k = np.arange(0, len(x), 50)  # every 25 m
    ele = bayreuth.lookup(lat[k], lon[k])
    prof = (np.r_[lat[k], lat[k][::-1]], np.r_[lon[k], lon[k][::-1]], np.r_[ele, ele[::-1]])
    on, est = replay(vd, None, profile=ProfileTracker(*prof), baro=False)
    moving = (vd.columns["speed_mps"] > 0.05) & np.isfinite(est)
    rmse = float(np.sqrt(np.mean((est - vd.truth_slope)[moving] ** 2)))
    print(f"online, outside profile + GNSS only: slope RMSE {rmse:.4f}")
    assert np.mean((on.masks[moving] & F.SRC_PROFILE) > 0) > 0.9
    assert rmse < 0.03


def test_online_gnss_ground_speed_when_wheel_speed_lost(bayreuth):
    vd = virtual_drive(bayreuth, seed=0)
    on, est = replay(vd, bayreuth, motor=False)
    truth_d = vd.truth_distance_m[-1]
    print(f"distance from GNSS ground speed {on.dist:.0f} m, wheels {truth_d:.0f} m")
    assert abs(on.dist - truth_d) < 0.05 * truth_d
    h = {x.name: x for x in on.health()}
    assert "GNSS ground speed" in h["elevation: odometry"].message
    moving = (vd.columns["speed_mps"] > 0.05) & np.isfinite(est) & (vd.columns["t_s"] > 70)
    rmse = float(np.sqrt(np.mean((est - vd.truth_slope)[moving] ** 2)))
    print(f"slope RMSE without wheel speed {rmse:.4f}")
    assert rmse < 0.02
