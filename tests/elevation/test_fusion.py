"""Fusion: analytic slopes, the virtual drive over real terrain, calibration, faults and losses."""

from __future__ import annotations

import numpy as np
import pytest
from elevation_helpers import real_data_dir, write_hgt

from biro_core.atmosphere import G0, ISA_LAPSE_K_PER_M, R_DRY_AIR, ZERO_C_K, pressure_isa
from biro_elevation import fusion as F
from biro_elevation import sources as S
from biro_elevation.dem import DemSource
from biro_elevation.virtual import grade_energy_uphill, route_points, virtual_drive

MASS = 449.0  # Biro + 80 kg crew


def isa(h, t_sl_c=12.0, p_sl=101_325.0):
    """ISA lapse-rate atmosphere (pressure Pa, air temperature °C at h): the estimator uses the
    different isothermal-layer formula with the measured temperature."""
    return pressure_isa(h, t_sl_c + ZERO_C_K, p_sl), t_sl_c - ISA_LAPSE_K_PER_M * h


def straight_ride(
    slope=0.04, v=10.0, rate=10.0, length=1000.0, stand_s=0.0, stand_at=500.0, seed=0, drift_pa_per_h=50.0
):
    """Straight road of constant slope, optional standstill; baro with BME280 noise and drift."""
    rng = np.random.default_rng(seed)
    dt = 1 / rate
    t, s, out_t, out_s, out_v = 0.0, 0.0, [], [], []
    stood = 0.0
    while s < length:
        moving = not (s >= stand_at and stood < stand_s)
        vv = v if moving else 0.0
        if not moving:
            stood += dt
        out_t.append(t)
        out_s.append(s)
        out_v.append(vv)
        s += vv * dt
        t += dt
    t_s, x, speed = np.array(out_t), np.array(out_s), np.array(out_v)
    h = 200.0 + slope * x
    p, temp = isa(h)
    p = p - drift_pa_per_h * t_s / 3600 + rng.normal(0, 0.2, len(t_s))
    cols = {"t_s": t_s, "speed_mps": speed, "pressure_pa": p, "ambient_temp_c": np.round(temp, 2)}
    return cols, h, x


# ------------------------------------------------------------------------------ analytic
def test_hypsometric_recovers_isothermal_heights():
    h = np.linspace(0, 500, 51)
    T = 5.0
    p = 100_000.0 * np.exp(-G0 * h / (R_DRY_AIR * (T + ZERO_C_K)))
    z = S.baro_altitude(p, np.full_like(h, T), np.arange(len(h)))
    assert np.max(np.abs(z - h)) < 1e-6


def test_atmosphere_formulas_against_the_standard_atmosphere():
    """ISA (ICAO Doc 7488): 898.746 hPa at 1000 m, 794.952 hPa at 2000 m above 1013.25 hPa / 15 °C;
    and the hypsometric step inverts the isothermal layer exactly."""
    from biro_core.atmosphere import P0_SEA_LEVEL, altitude_difference, pressure_at_altitude

    assert pressure_isa(1000.0, 288.15) == pytest.approx(89_874.6, abs=0.5)
    assert pressure_isa(2000.0, 288.15) == pytest.approx(79_495.2, abs=0.5)
    p = pressure_at_altitude(123.4, 280.0)
    assert altitude_difference(P0_SEA_LEVEL, p, 280.0) == pytest.approx(123.4, abs=1e-9)
    assert isinstance(altitude_difference(100_000.0, 99_000.0, 288.15), float)  # the live path's scalar


def test_temperature_compensation_matters():
    """A 30 °C day stretches the height scale ~+9 % against 5 °C: the formula must use T."""
    h = np.linspace(0, 100, 11)
    for T in (5.0, 30.0):
        p = 100_000.0 * np.exp(-G0 * h / (R_DRY_AIR * (T + ZERO_C_K)))
        t = np.arange(len(h))
        assert S.baro_altitude(p, np.full_like(h, T), t)[-1] == pytest.approx(100.0, abs=1e-6)
        wrong = S.baro_altitude(p, np.full_like(h, 15.0), t)[-1]
        assert abs(wrong - 100.0) > 3.0


@pytest.mark.parametrize("slope", [0.04, -0.06, 0.0])
def test_constant_slope_recovered(slope):
    cols, h, _x = straight_ride(slope=slope)
    r = F.fuse_ride(cols, None)
    mid = slice(len(h) // 5, -len(h) // 5)
    err = r.slope[mid] - slope
    assert np.sqrt(np.mean(err**2)) < 0.002
    assert r.sources == ["barometer"]
    assert any("relative to the ride start" in w for w in r.warnings)
    # relative altitude: the rise along the road, start to end
    assert (r.altitude_m[-1] - r.altitude_m[0]) == pytest.approx(h[-1] - h[0], abs=0.3)


def test_standstill_does_not_blow_up_slope():
    cols, _h, _x = straight_ride(slope=0.05, stand_s=600.0, stand_at=500.0, drift_pa_per_h=200.0)
    for smooth in (False, True):
        r = F.fuse_ride(cols, None, smooth=smooth)
        stand = cols["speed_mps"] == 0
        assert stand.sum() > 5000
        s = r.slope[stand]
        print(
            f"smooth={smooth}: slope at standstill {s.min():.4f}..{s.max():.4f}, std max {r.slope_std[stand].max():.4f}"
        )
        assert np.all(np.abs(s - 0.05) < 0.01)
        assert np.all(np.isfinite(r.slope_std)) and r.slope_std.max() <= F.FusionConfig().init_slope_std * 1.5


def test_gnss_sigma_gated_by_pdop():
    s = S.gnss_sigma(np.array([1.5, 4.0, 6.0, 7.0, 7.5, np.nan]), 6, base_m=2.5, max_pdop=7.0)
    assert s[0] == pytest.approx(3.75) and s[1] == pytest.approx(10.0)
    assert s[2] > s[1] and np.isfinite(s[3])
    assert np.isinf(s[4])  # poor: rejected
    assert s[5] == pytest.approx(12.5)  # missing pDOP counts as acceptable (5)


def test_no_source_at_all_is_reported_not_raised():
    cols = {"t_s": np.arange(10.0), "speed_mps": np.ones(10)}
    r = F.fuse_ride(cols, None)
    assert r.sources == [] and np.isnan(r.slope).all()
    assert any("no elevation source" in w for w in r.warnings)


def test_pressure_spike_refused():
    cols, _h, _x = straight_ride(slope=0.03)
    clean = F.fuse_ride(cols, None)
    p = cols["pressure_pa"].copy()
    p[300] += 800.0  # 70 m in one sample
    p[301:303] = np.nan
    r = F.fuse_ride({**cols, "pressure_pa": p}, None)
    assert any("spike" in w and "t=30.0" in w for w in r.warnings)
    assert np.max(np.abs(r.slope - clean.slope)) < 0.005


# ------------------------------------------------------------------------------ virtual drive (real tile)
@pytest.fixture(scope="module")
def bayreuth():
    d = real_data_dir()
    if d is None or not (d / "dem" / "N49E011.hgt.zip").is_file():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (dem/N49E011.hgt.zip)")
    return DemSource(d / "dem")


SINGLE = {
    "barometer": ["t_s", "speed_mps", "pressure_pa", "ambient_temp_c"],
    "dem": ["t_s", "speed_mps", "lat_deg", "lon_deg", "pdop"],
    "gnss": ["t_s", "speed_mps", "lat_deg", "lon_deg", "gnss_alt_m", "pdop"],
}


def _score(vd, r):
    c = vd.columns
    moving = c["speed_mps"] > 0.05
    e = (r.slope - vd.truth_slope)[moving]
    rmse = float(np.sqrt(np.mean(e**2)))
    cover = float(np.mean(np.abs(e) <= r.slope_std[moving]))
    energy = grade_energy_uphill(r.slope, c["speed_mps"], c["t_s"], MASS)
    return rmse, cover, energy


@pytest.fixture(scope="module")
def drive(bayreuth):
    vd = virtual_drive(bayreuth, seed=0)
    res = {"fusion": F.fuse_ride(vd.columns, bayreuth)}
    for name, keys in SINGLE.items():
        res[name] = F.fuse_ride({k: vd.columns[k] for k in keys}, bayreuth if name == "dem" else None)
    return vd, res


def test_virtual_drive_fusion_beats_every_single_source(drive):
    vd, res = drive
    c = vd.columns
    e_true = grade_energy_uphill(vd.truth_slope, c["speed_mps"], c["t_s"], MASS)
    print(
        f"\nvirtual drive: {vd.truth_distance_m[-1]:.0f} m, {c['t_s'][-1]:.0f} s, "
        f"uphill grade energy truth {e_true / 1e3:.1f} kJ"
    )
    scores = {k: _score(vd, r) for k, r in res.items()}
    for k, (rmse, cover, en) in scores.items():
        print(
            f"  {k:10s} slope RMSE {rmse:.5f}  within ±1σ {100 * cover:4.1f} %  "
            f"grade energy {en / 1e3:6.1f} kJ ({100 * (en / e_true - 1):+5.1f} %)"
        )
    for k in SINGLE:
        assert scores["fusion"][0] < scores[k][0], k
    assert scores["gnss"][0] > 3 * scores["fusion"][0]  # the paper: GNSS altitude unusable for slope


def test_grade_energy_within_2pct(drive):
    vd, res = drive
    c = vd.columns
    e_true = grade_energy_uphill(vd.truth_slope, c["speed_mps"], c["t_s"], MASS)
    e_fused = _score(vd, res["fusion"])[2]
    e_gnss = _score(vd, res["gnss"])[2]
    assert abs(e_fused / e_true - 1) < 0.02
    assert abs(e_fused - e_true) < abs(e_gnss - e_true)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slope_uncertainty_calibrated(bayreuth, seed):
    vd = virtual_drive(bayreuth, seed=seed) if seed else None
    if vd is None:
        vd = virtual_drive(bayreuth, seed=0)
    r = F.fuse_ride(vd.columns, bayreuth)
    rmse, cover, _ = _score(vd, r)
    print(f"seed {seed}: {100 * cover:.1f} % of true slopes within ±1σ (RMSE {rmse:.4f})")
    assert 0.55 <= cover <= 0.80


def test_online_filter_worse_than_smoother_but_usable(bayreuth, drive):
    vd, res = drive
    online = F.fuse_ride(vd.columns, bayreuth, smooth=False)
    r_on, cov_on, _ = _score(vd, online)
    r_off = _score(vd, res["fusion"])[0]
    print(f"online slope RMSE {r_on:.4f} (±1σ {100 * cov_on:.0f} %), smoothed {r_off:.4f}")
    assert r_off < r_on < 3 * r_off
    assert r_on < _score(vd, res["gnss"])[0]


def test_gnss_jumps_are_refused_not_cliffs(bayreuth, drive):
    vd, res = drive
    c = dict(vd.columns)
    lat = c["lat_deg"].copy()
    t = c["t_s"]
    jump = (t > 200) & (t < 208)
    lat[jump] += 300 / 111_195  # 300 m north for 8 s (multipath)
    lat[np.argmin(np.abs(t - 400.0))] -= 800 / 111_195  # one fix 800 m off
    c["lat_deg"] = lat
    # DEM alone loses the 9 refused fixes' information, so it may lose some accuracy, not more
    dem_only = {k: c[k] for k in SINGLE["dem"]}
    for name, cols, dem, tol in (("fusion", c, bayreuth, 1.1), ("dem", dem_only, bayreuth, 1.3)):
        r = F.fuse_ride(cols, dem)
        assert any("jump" in w for w in r.warnings), r.warnings
        clean = _score(vd, res[name])[0]
        hit = _score(vd, r)[0]
        print(f"{name}: slope RMSE with jumps {hit:.4f}, clean {clean:.4f}")
        assert hit < tol * clean
        assert np.max(np.abs(r.slope)) < np.max(np.abs(vd.truth_slope)) + 0.05


def test_frozen_barometer_detected(bayreuth, drive):
    vd, res = drive
    c = dict(vd.columns)
    p = c["pressure_pa"].copy()
    t = c["t_s"]
    frozen = (t > 250) & (t < 340)  # moving, uphill and downhill parts
    p[frozen] = p[np.flatnonzero(frozen)[0]]
    c["pressure_pa"] = p
    r = F.fuse_ride(c, bayreuth)
    assert any("frozen" in w and "t=250" in w for w in r.warnings), r.warnings
    # the same fault made invisible to both checks (exact repeats, held samples) by a ±0.01 Pa
    # dither: what trusting the frozen reading costs
    dith = p.copy()
    dith[frozen] += 0.01 * (-1.0) ** np.arange(int(frozen.sum()))
    naive = F.fuse_ride({**c, "pressure_pa": dith}, bayreuth)
    e = np.abs(r.slope - vd.truth_slope)[frozen]
    e_naive = np.abs(naive.slope - vd.truth_slope)[frozen]
    print(
        f"frozen baro: slope RMSE there {np.sqrt(np.mean(e**2)):.4f} (undetected: {np.sqrt(np.mean(e_naive**2)):.4f})"
    )
    assert np.sqrt(np.mean(e**2)) < 0.5 * np.sqrt(np.mean(e_naive**2))
    assert np.sqrt(np.mean(e**2)) < 0.03  # DEM carries the slope there: noisier, no cliff


def test_no_dem_tile_for_the_area(tmp_path, drive):
    vd, _res = drive
    write_hgt(tmp_path, 10, 10)  # a tile somewhere else
    r = F.fuse_ride(vd.columns, DemSource(tmp_path))
    assert "dem" not in r.sources and "barometer" in r.sources
    assert any("no tile covers" in w and "N49E011" in w for w in r.warnings)
    assert _score(vd, r)[0] < 0.006


def test_outside_profile_matched_from_gpx(tmp_path, bayreuth, drive):
    vd, _res = drive
    x, lat, lon = route_points()
    k = np.arange(0, len(x), 50)  # every 25 m, out and back
    ele = bayreuth.lookup(lat[k], lon[k])
    plat = np.concatenate([lat[k], lat[k][::-1]])
    plon = np.concatenate([lon[k], lon[k][::-1]])
    pele = np.concatenate([ele, ele[::-1]])
    gpx = tmp_path / "plan.gpx"
    pts = "".join(
        f'<trkpt lat="{a:.7f}" lon="{b:.7f}"><ele>{e:.1f}</ele></trkpt>'
        for a, b, e in zip(plat, plon, pele, strict=True)
    )
    gpx.write_text(
        f'<?xml version="1.0"?><gpx xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{pts}</trkseg></trk></gpx>'
    )
    la, lo, el = S.read_gpx(gpx)
    assert len(la) == 2 * len(k)
    c = vd.columns
    ok = S.gate_track(c["t_s"], c["lat_deg"], c["lon_deg"], vd.truth_distance_m)
    lat_t = np.where(ok, c["lat_deg"], np.nan)
    tracker = S.ProfileTracker(la, lo, el)
    prof = np.full(len(lat_t), np.nan)
    for i in np.flatnonzero(np.isfinite(lat_t)):
        prof[i] = tracker.match(lat_t[i], c["lon_deg"][i], vd.truth_distance_m[i])
    got = np.isfinite(prof)
    err = prof[got] - vd.truth_altitude_m[got]
    print(f"profile matched at {got.sum()} fixes, RMSE {np.sqrt(np.mean(err**2)):.2f} m")
    assert got.sum() > 0.9 * np.isfinite(lat_t).sum()
    assert np.sqrt(np.mean(err**2)) < 1.0
    # fusion with the profile alone (no barometer): as good as the DEM, far better than GNSS alone
    cols = {"t_s": c["t_s"], "speed_mps": c["speed_mps"], "elevation_m": prof}
    r = F.fuse_ride(cols, None)
    assert r.sources == ["profile"]
    assert _score(vd, r)[0] < 0.6 * _score(vd, _res["gnss"])[0]
    # the same through fuse_ride's own matching (profile=GPX arrays), GNSS track from the ride
    cols2 = {k: c[k] for k in ("t_s", "speed_mps", "lat_deg", "lon_deg", "pdop")}
    r2 = F.fuse_ride(cols2, None, profile=(la, lo, el))
    assert r2.sources == ["profile"]
    assert _score(vd, r2)[0] < 0.6 * _score(vd, _res["gnss"])[0]
    far = F.fuse_ride(cols2, None, profile=(la + 1.0, lo, el))  # a profile of somewhere else
    assert far.sources == [] and any("no point within reach" in w for w in far.warnings)


def test_gpx_unreadable(tmp_path):
    p = tmp_path / "bad.gpx"
    p.write_text("<gpx><trk><trkpt lat='1'")
    with pytest.raises(S.BiroInputError, match="bad.gpx"):
        S.read_gpx(p)


def test_online_filter_class_matches_fuse_ride_forward():
    """ElevationFilter driven by hand, sample by sample, gives what fuse_ride(smooth=False) gives."""
    cols, _h, _x = straight_ride(slope=0.03, length=300.0)
    ref = F.fuse_ride(cols, None, smooth=False)
    f = F.ElevationFilter(absolute=False)
    z = S.baro_altitude(cols["pressure_pa"], cols["ambient_temp_c"], cols["t_s"])
    t, v = cols["t_s"], cols["speed_mps"]
    out = []
    for i in range(len(t)):
        if i:
            f.predict(t[i] - t[i - 1], 0.5 * (v[i] + v[i - 1]) * (t[i] - t[i - 1]))
        f.update(F.SRC_BARO, z[i], f.cfg.sigma_baro_m)
        out.append(f.slope[0])
    assert np.allclose(out, ref.slope, atol=1e-9)


def test_sample_and_hold_log_counts_each_sample_once(drive, bayreuth):
    """A bus log exported at the 50 Hz motor rate repeats every slower sensor's last value."""
    vd, res = drive
    c = vd.columns
    t10 = c["t_s"]
    t50 = np.arange(t10[0], t10[-1], 0.02)
    hold = np.searchsorted(t10, t50 + 1e-9, side="right") - 1
    cols = {"t_s": t50, "speed_mps": np.interp(t50, t10, c["speed_mps"])}
    for k in ("pressure_pa", "ambient_temp_c"):
        cols[k] = c[k][hold]
    fix_rows = np.flatnonzero(np.isfinite(c["lat_deg"]))
    last_fix = np.searchsorted(t10[fix_rows], t50 + 1e-9, side="right") - 1
    has = last_fix >= 0
    for k in ("lat_deg", "lon_deg", "gnss_alt_m", "pdop"):
        a = np.full(len(t50), np.nan)
        a[has] = c[k][fix_rows[last_fix[has]]]
        # the garage dropout: a bus log shows "not available" again, not the old fix
        gone = np.interp(t50, t10, np.isfinite(c[k]).astype(float)) == 0
        a[gone & (t50 > 100)] = np.nan
        cols[k] = a
    r = F.fuse_ride(cols, bayreuth)
    assert any("sample-and-hold" in w for w in r.warnings)
    truth = np.interp(t50, t10, vd.truth_slope)
    moving = cols["speed_mps"] > 0.05
    e = (r.slope - truth)[moving]
    rmse = float(np.sqrt(np.mean(e**2)))
    cover = float(np.mean(np.abs(e) <= r.slope_std[moving]))
    print(f"50 Hz held log: slope RMSE {rmse:.4f} (10 Hz {_score(vd, res['fusion'])[0]:.4f}), ±1σ {100 * cover:.0f} %")
    assert rmse < 1.2 * _score(vd, res["fusion"])[0]
    assert 0.55 <= cover <= 0.85


def test_clock_jump_and_nan_cells_degrade_gracefully():
    cols, h, _x = straight_ride(slope=0.04, length=1200.0)
    ref = F.fuse_ride(cols, None)
    c = {k: v.copy() for k, v in cols.items()}
    n = len(c["t_s"])
    c["t_s"][n // 2 :] += 3600.0  # the logger's clock jumps an hour forward while driving
    rng = np.random.default_rng(5)
    for k in ("pressure_pa", "ambient_temp_c", "speed_mps"):
        c[k][rng.random(n) < 0.05] = np.nan  # 5 % empty cells
    r = F.fuse_ride(c, None)
    assert any("gap" in w and "3600" in w for w in r.warnings), r.warnings
    # the jump adds at most max_dt_s of travel, not 36 km
    assert r.distance_m[-1] - ref.distance_m[-1] < 10.0 * F.FusionConfig().max_dt_s + 1.0
    mid = slice(n // 5, -n // 5)
    assert np.sqrt(np.mean((r.slope[mid] - 0.04) ** 2)) < 0.003
    assert np.isfinite(r.slope).all() and np.isfinite(r.altitude_m).all()


def test_coarse_pressure_resolution_is_not_called_frozen():
    """A logger writing whole pascals: on a flat stretch the value may hold for seconds."""
    cols, _h, _x = straight_ride(slope=0.0, length=400.0, drift_pa_per_h=0.0)
    p = np.round(97_000.0 + np.random.default_rng(0).normal(0, 0.3, len(cols["t_s"])))
    runs = np.diff(np.flatnonzero(np.diff(np.r_[np.nan, p, np.nan]) != 0))
    assert runs.max() > 30  # the data holds runs longer than frozen_s = 3 s at 10 Hz
    ok = S.check_pressure(p, cols["t_s"], frozen_s=3.0, report=(rep := S.SourceReport()))
    assert not any("frozen" in m for m in rep.messages), rep.messages
    changed = np.r_[True, np.diff(p) != 0]
    assert ok[changed].all()  # every new value used; a repeat carries no news (held or not) and is not fused twice
    assert not ok[~changed].any()
    frozen = p.copy()
    frozen[100:] = frozen[100]  # then it really freezes for 30 s
    rep2 = S.SourceReport()
    S.check_pressure(frozen, cols["t_s"], frozen_s=3.0, report=rep2)
    assert any("frozen" in m for m in rep2.messages)


@pytest.mark.parametrize("bias", [0.0, 0.03])
def test_accelerometer_sharpens_a_coarse_profile(bayreuth, bias):
    """A planner profile every 500 m (metre-rounded, straight between) misses the short hills; the
    accelerometer (dv/dt + g·sin α, pitch, vibration, a mounting bias) sees them, and the profile
    holds the bias: the fused slope is much closer to the true road than the profile's, and the fused
    altitude stays on the profile's level, which the accelerometer alone cannot give."""
    vd = virtual_drive(bayreuth, seed=4, include_profile=True, profile_step_m=500.0, accel_bias_mps2=bias)
    c = vd.columns
    keys = ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")
    coarse = F.fuse_ride({k: c[k] for k in (*keys, "elevation_m")})
    accel = F.fuse_ride({k: c[k] for k in (*keys, "accel_long_mps2")})
    both = F.fuse_ride({k: c[k] for k in (*keys, "elevation_m", "accel_long_mps2")})
    rmse = {name: _score(vd, r)[0] for name, r in (("profile", coarse), ("accel", accel), ("both", both))}
    print(f"\nbias {bias} m/s²: slope RMSE " + ", ".join(f"{k} {v:.4f}" for k, v in rmse.items()))
    assert both.sources == ["profile", "accelerometer"]
    assert rmse["both"] < 0.5 * rmse["profile"]
    assert rmse["both"] < 1.5 * rmse["accel"]  # the profile's straight segments cost a little sharpness
    # the altitude stays on the profile's level: the bias (0.3 % of g) does not make it drift away
    moving = c["speed_mps"] > 0.05
    err_both = np.percentile(np.abs(both.altitude_m - vd.truth_altitude_m)[moving], 95)
    err_profile = np.percentile(np.abs(coarse.altitude_m - vd.truth_altitude_m)[moving], 95)
    assert err_both < err_profile + 0.5
    # alone, the accelerometer gives a relative altitude and says so
    assert any("relative" in w for w in accel.warnings)


def test_accelerometer_slope_is_zero_for_a_flat_road_under_acceleration():
    """Accelerating and braking on a flat road: the accelerometer reads dv/dt only, so its slope is 0
    within noise — the speed derivative and the accelerometer are filtered alike (no lag = no false hill)."""
    t = np.arange(0.0, 120.0, 0.1)
    v = 8.0 + 6.0 * np.sin(2 * np.pi * t / 20.0)  # ±1.9 m/s² swings
    a = np.gradient(v, t)
    z = F.accel_slope(t, v, a, F.FusionConfig())
    assert np.nanmax(np.abs(z[20:-20])) < 2e-3
    # on a 4 % road the same swings give 4 %
    z = F.accel_slope(t, v, a + G0 * np.sin(np.arctan(0.04)), F.FusionConfig())
    assert abs(np.nanmedian(z) - np.sin(np.arctan(0.04))) < 1e-3
    # standing: no slope from the accelerometer at all
    assert np.isnan(F.accel_slope(t, np.zeros_like(t), a, F.FusionConfig())).all()


@pytest.mark.parametrize(
    "column, values",
    [("t_s", 0.0), ("speed_mps", -1.0), ("speed_mps", np.inf), ("pressure_pa", 1e12), ("lat_deg", np.nan)],
)
def test_degenerate_columns_are_warnings_not_exceptions(column, values):
    """All time stamps equal (no rate for the accelerometer's dv/dt), only negative or infinite
    speeds (no wheel distance), absurd pressures, no position: fuse_ride says so and goes on."""
    n = 50
    rng = np.random.default_rng(0)
    cols = {
        "t_s": np.arange(n) * 0.1, "speed_mps": np.full(n, 5.0), "pressure_pa": 97_000 + rng.normal(0, 1, n),
        "ambient_temp_c": np.full(n, 10.0), "lat_deg": 49.95 + np.arange(n) * 1e-5, "lon_deg": np.full(n, 11.57),
        "gnss_alt_m": np.full(n, 340.0), "pdop": np.full(n, 2.0), "accel_long_mps2": np.zeros(n),
    }
    cols[column] = np.full(n, values)
    r = F.fuse_ride(cols, None)
    assert len(r.slope) == n and r.warnings
