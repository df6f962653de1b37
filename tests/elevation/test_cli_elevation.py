"""`biro elevation RIDE --dem DIR --csv OUT.csv [--plot OUT.png]` end to end (contract §5)."""

from __future__ import annotations

import numpy as np
import pytest
from elevation_helpers import real_data_dir

from biro_core.cli import main
from biro_core.telemetry import read_telemetry, telemetry_from_columns, write_telemetry
from biro_elevation.dem import DemSource
from biro_elevation.fusion import fuse_ride
from biro_elevation.virtual import virtual_drive


@pytest.fixture(scope="module")
def ride(tmp_path_factory):
    d = real_data_dir()
    if d is None or not (d / "dem" / "N49E011.hgt.zip").is_file():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (dem/N49E011.hgt.zip)")
    dem_dir = d / "dem"
    vd = virtual_drive(DemSource(dem_dir), seed=3, include_profile=True)
    path = tmp_path_factory.mktemp("ride") / "ride.csv"
    write_telemetry(path, telemetry_from_columns(vd.columns, {"vehicle": "biro", "ride_id": "virtual-3"}))
    return path, dem_dir, vd


def test_elevation_cli_writes_ride_with_slope(ride, tmp_path, capsys):
    path, dem_dir, vd = ride
    out, png = tmp_path / "out.csv", tmp_path / "fig9.png"
    rc = main(["elevation", str(path), "--dem", str(dem_dir), "--csv", str(out), "--plot", str(png)])
    assert rc == 0, capsys.readouterr().err
    src = read_telemetry(path)
    got = read_telemetry(out)
    assert got.meta.get("ride_id") == "virtual-3"
    for name, col in src.columns.items():  # the ride itself is kept, column by column
        np.testing.assert_allclose(got.columns[name], col, equal_nan=True, rtol=1e-9, atol=1e-9)
    for name in ("altitude_m", "slope", "slope_std"):
        assert name in got.columns and np.isfinite(got.columns[name]).all()
    # the file holds what the function computes, and it is close to the truth
    ref = fuse_ride(src.columns, DemSource(dem_dir))
    np.testing.assert_allclose(got.columns["slope"], ref.slope, atol=1e-6)
    moving = src.columns["speed_mps"] > 0.05
    rmse = np.sqrt(np.mean((got.columns["slope"] - vd.truth_slope)[moving] ** 2))
    assert rmse < 0.005
    assert png.stat().st_size > 20_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_elevation_cli_online_mode(ride, tmp_path):
    path, dem_dir, _vd = ride
    out = tmp_path / "online.csv"
    assert main(["elevation", str(path), "--dem", str(dem_dir), "--csv", str(out), "--online"]) == 0
    assert "slope_std" in read_telemetry(out).columns


def test_elevation_cli_bad_inputs(tmp_path, capsys):
    assert main(["elevation", str(tmp_path / "nope.csv"), "--csv", str(tmp_path / "o.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("# biro-telemetry: 1\nt_s,speed_mps\n0,1\n")  # required battery columns missing
    assert main(["elevation", str(bad), "--csv", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and err.count("\n") == 1
    nosrc = tmp_path / "nosrc.csv"
    nosrc.write_text("# biro-telemetry: 1\nt_s,speed_mps,battery_voltage_v,battery_current_a\n0,1,48,5\n1,1,48,5\n")
    assert main(["elevation", str(nosrc), "--csv", str(tmp_path / "o.csv")]) == 2
    assert "no elevation source" in capsys.readouterr().err
    ok = tmp_path / "ok.csv"
    ok.write_text(
        "# biro-telemetry: 1\nt_s,speed_mps,battery_voltage_v,battery_current_a,pressure_pa\n"
        "0,1,48,5,98000\n1,1,48,5,97999.9\n"
    )
    assert main(["elevation", str(ok), "--dem", str(tmp_path / "missing_dir"), "--csv", str(tmp_path / "o.csv")]) == 2
    assert "missing_dir" in capsys.readouterr().err


def test_elevation_cli_gpx_profile(ride, tmp_path):
    path, _dem_dir, vd = ride
    src = read_telemetry(path)
    c = src.columns
    k = np.flatnonzero(np.isfinite(c["lat_deg"]))[::10]
    h = vd.truth_altitude_m
    pts = "".join(
        f'<trkpt lat="{c["lat_deg"][i]:.7f}" lon="{c["lon_deg"][i]:.7f}"><ele>{h[i]:.1f}</ele></trkpt>' for i in k
    )
    gpx = tmp_path / "plan.gpx"
    gpx.write_text(f'<gpx xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{pts}</trkseg></trk></gpx>')
    out = tmp_path / "g.csv"
    assert main(["elevation", str(path), "--gpx", str(gpx), "--csv", str(out)]) == 0
    got = read_telemetry(out).columns
    moving = c["speed_mps"] > 0.05
    assert np.sqrt(np.mean((got["slope"] - vd.truth_slope)[moving] ** 2)) < 0.005
    assert main(["elevation", str(path), "--gpx", str(tmp_path / "none.gpx"), "--csv", str(out)]) == 2
