"""DEM tiles: real SRTM against outside truth, analytic planes, voids, borders, cache, bad files."""

from __future__ import annotations

import re
import zipfile

import numpy as np
import pytest
import tifffile
from elevation_helpers import plane, write_hgt

from biro_core.cli import main
from biro_core.errors import BiroInputError
from biro_elevation import dem as D


# ------------------------------------------------------------------------------ real tiles
def test_bayreuth_reference_points(real_dem_dir):
    d = D.DemSource(real_dem_dir)
    h = d.lookup([49.958233, 49.949784], [11.558647, 11.57517])
    print("Bayreuth:", h, "truth 330, 337")
    assert abs(h[0] - 330.0) <= 1.5
    assert abs(h[1] - 337.0) <= 1.5


def test_andorra_gpx_elevations(real_dem_dir):
    txt = (real_dem_dir / "andorra_for_map_matching.gpx").read_text()
    pts = re.findall(r'lat="([-\d.]+)"\s+lon="([-\d.]+)">\s*<ele>([-\d.]+)</ele>', txt)
    a = np.array(pts, float)
    assert len(a) == 21
    h = D.DemSource(real_dem_dir).lookup(a[:, 0], a[:, 1])
    err = np.abs(h - a[:, 2])
    print(f"Andorra: median |err| {np.median(err):.2f} m, max {err.max():.2f} m")
    assert np.median(err) <= 1.0
    assert np.all(np.isfinite(h))


def test_cli_dem_real(real_dem_dir, capsys):
    assert main(["dem", "49.958233", "11.558647", "--dem", str(real_dem_dir)]) == 0
    assert abs(float(capsys.readouterr().out) - 330.0) <= 1.5


# ------------------------------------------------------------------------------ synthetic tiles
def test_plane_exact_and_vectorized(tmp_path):
    write_hgt(tmp_path, 49, 11)
    d = D.DemSource(tmp_path)
    rng = np.random.default_rng(1)
    lat = 49 + rng.random(2000)
    lon = 11 + rng.random(2000)
    h = d.lookup(lat, lon)
    # posts are rounded to whole metres, so the plane is recovered to within 0.5 m
    assert np.max(np.abs(h - plane(lat, lon, 49, 11))) <= 0.5 + 1e-9
    assert d.height(49.5, 11.5) == pytest.approx(plane(49.5, 11.5, 49, 11), abs=0.5)


def test_bilinear_between_posts(tmp_path):
    n = 1201
    g = np.zeros((n, n))
    g[0, 0], g[0, 1], g[1, 0], g[1, 1] = 100, 200, 300, 400  # NW corner cell of N49E011
    write_hgt(tmp_path, 49, 11, grid=g)
    d = D.DemSource(tmp_path)
    s = 1 / (n - 1)
    # a quarter of the way east and half the way south from the north-west post
    h = d.height(50 - 0.5 * s, 11 + 0.25 * s)
    assert h == pytest.approx(0.5 * (100 + 0.25 * 100) + 0.5 * (300 + 0.25 * 100))


def test_one_arcsecond_zipped(tmp_path):
    write_hgt(tmp_path, 49, 11, n=3601, zipped=True)
    d = D.DemSource(tmp_path)
    assert d.entries[0].spacing == pytest.approx(1 / 3600)
    assert d.height(49.25, 11.75) == pytest.approx(plane(49.25, 11.75, 49, 11), abs=0.5)


def test_voids_filled_small_reported_large(tmp_path):
    n = 1201
    write_hgt(tmp_path, 49, 11, voids=[(slice(100, 103), slice(200, 203)), (slice(600, 700), slice(600, 700))])
    d = D.DemSource(tmp_path, fill_radius=4)
    s = 1 / (n - 1)
    lat_small, lon_small = 50 - 101.5 * s, 11 + 201.5 * s
    lat_big, lon_big = 50 - 650 * s, 11 + 650 * s
    h, r = d.lookup_detailed([lat_small, lat_big], [lon_small, lon_big])
    assert r[0] == D.OK and abs(h[0] - plane(lat_small, lon_small, 49, 11)) < 1.0
    assert r[1] == D.VOID and np.isnan(h[1])
    assert any("void posts" in m for m in d.issues)
    with pytest.raises(BiroInputError, match="void"):
        d.height(lat_big, lon_big)


def test_across_tile_border_hgt(tmp_path):
    write_hgt(tmp_path, 49, 11)
    write_hgt(tmp_path, 49, 12)
    write_hgt(tmp_path, 50, 11)
    d = D.DemSource(tmp_path)
    lon = np.linspace(11.999, 12.001, 41)
    lat = np.full_like(lon, 49.3)
    h = d.lookup(lat, lon)
    assert np.all(np.isfinite(h))
    assert np.max(np.abs(h - plane(lat, lon, 49, 11))) <= 0.5 + 1e-9
    lat2 = np.linspace(49.999, 50.001, 41)
    h2 = d.lookup(lat2, np.full_like(lat2, 11.4))
    assert np.max(np.abs(h2 - plane(lat2, 11.4, 49, 11))) <= 0.5 + 1e-9


def _write_tif(path, lat_top_edge, lon_left_edge, rows, cols, step, area=True):
    """A geographic GeoTIFF of the plane; area pixels' centres sit half a step inside the edges."""
    half = 0.5 if area else 0.0
    lat = lat_top_edge - (np.arange(rows) + half) * step
    lon = lon_left_edge + (np.arange(cols) + half) * step
    data = plane(lat[:, None], lon[None, :], 49.0, 11.0).astype(np.float32)
    keys = [1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1 if area else 2, 2048, 0, 1, 4326]
    tifffile.imwrite(
        path,
        data,
        extratags=[
            (33550, "d", 3, (step, step, 0.0), False),
            (33922, "d", 6, (0.0, 0.0, 0.0, lon_left_edge, lat_top_edge, 0.0), False),
            (34735, "H", len(keys), keys, False),
        ],
    )


def test_geotiff_and_border_between_area_tiles(tmp_path):
    step = 0.01
    _write_tif(tmp_path / "west.tif", 49.5, 11.0, 50, 50, step)  # lon 11.0 .. 11.5 (edges)
    _write_tif(tmp_path / "east.tif", 49.5, 11.5, 50, 50, step)  # lon 11.5 .. 12.0
    d = D.DemSource(tmp_path)
    lon = np.linspace(11.40, 11.60, 81)  # crosses the half-pixel strips on both sides of 11.5
    lat = np.full_like(lon, 49.2)
    h = d.lookup(lat, lon)
    assert np.all(np.isfinite(h)), lon[~np.isfinite(h)]
    assert np.max(np.abs(h - plane(lat, lon, 49, 11))) < 1e-3


def test_geotiff_pixel_is_point(tmp_path):
    _write_tif(tmp_path / "p.tif", 49.5, 11.0, 30, 30, 0.01, area=False)
    d = D.DemSource(tmp_path)
    assert d.height(49.4, 11.1) == pytest.approx(plane(49.4, 11.1, 49, 11), abs=1e-3)


def test_lru_cache_bounded(tmp_path):
    write_hgt(tmp_path, 49, 11)
    write_hgt(tmp_path, 49, 12)
    one = 1201 * 1201 * 4
    d = D.DemSource(tmp_path, max_cache_bytes=int(one * 1.5))
    for _ in range(3):
        d.lookup(49.5, 11.5)
        d.lookup(49.5, 12.5)
    assert d.cached_bytes <= one * 1.5
    assert d.loads == 6  # alternating between two tiles with room for one: every lookup reloads
    d2 = D.DemSource(tmp_path, max_cache_bytes=one * 3)
    for _ in range(3):
        d2.lookup([49.5, 49.5], [11.5, 12.5])
    assert d2.loads == 2


# ------------------------------------------------------------------------------ bad input
def test_corrupt_and_truncated_zip_reported_good_tile_still_used(tmp_path):
    good = write_hgt(tmp_path, 49, 11, zipped=True)
    raw = good.read_bytes()
    (tmp_path / "N49E012.hgt.zip").write_bytes(raw[: len(raw) // 2])  # truncated
    (tmp_path / "N50E011.hgt.zip").write_bytes(b"not a zip at all" * 100)  # corrupt
    d = D.DemSource(tmp_path)
    h, r = d.lookup_detailed([49.5, 49.5, 50.5], [11.5, 12.5, 11.5])
    assert r.tolist() == [D.OK, D.BAD_TILE, D.BAD_TILE]
    assert np.isfinite(h[0]) and np.isnan(h[1:]).all()
    assert any("N49E012.hgt.zip" in m and "corrupt or truncated" in m for m in d.issues)
    with pytest.raises(D.DemTileError, match="N50E011"):
        d.height(50.5, 11.5)


def test_wrong_size_tile(tmp_path, capsys):
    (tmp_path / "N49E011.hgt").write_bytes(np.zeros(1000 * 1000, ">i2").tobytes())
    with pytest.raises(D.DemTileError, match=r"2000000 bytes.*wrong size"):
        D.read_hgt(tmp_path / "N49E011.hgt")
    assert main(["dem", "49.5", "11.5", "--dem", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "N49E011.hgt" in err and err.count("\n") == 1


def test_outside_every_tile_cli_exit_2(tmp_path, capsys):
    write_hgt(tmp_path, 49, 11)
    assert main(["dem", "10.0", "10.0", "--dem", str(tmp_path)]) == 2
    assert "outside every tile" in capsys.readouterr().err
    assert np.isnan(D.DemSource(tmp_path).lookup(10.0, 10.0)[0])


def test_garbled_posts_become_voids_not_cliffs(tmp_path):
    n = 1201
    i = np.arange(n)
    g = np.rint(plane((50 - i / (n - 1))[:, None], (11 + i / (n - 1))[None, :], 49, 11))
    g[500, 500] = 30000  # a flipped bit: 30 km spike
    write_hgt(tmp_path, 49, 11, grid=g)
    d = D.DemSource(tmp_path)
    s = 1 / (n - 1)
    h = d.height(50 - 500 * s, 11 + 500.3 * s)
    assert abs(h - plane(50 - 500 * s, 11 + 500.3 * s, 49, 11)) < 1.0
    assert any("1 implausible" in m for m in d.issues)


def test_zip_without_hgt(tmp_path):
    with zipfile.ZipFile(tmp_path / "N49E011.hgt.zip", "w") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(D.DemTileError, match="no .hgt"):
        D.DemSource(tmp_path).height(49.5, 11.5)


def test_geotiff_int16_nodata_and_projected_refused(tmp_path):
    step = 0.01
    rows = cols = 40
    lat = 49.5 - (np.arange(rows) + 0.5) * step
    lon = 11.0 + (np.arange(cols) + 0.5) * step
    data = np.rint(plane(lat[:, None], lon[None, :], 49.0, 11.0)).astype(np.int16)
    data[10:12, 10:12] = -9999  # GDAL nodata
    data[20, 20] = -32768
    keys = [1, 1, 0, 2, 1024, 0, 1, 2, 1025, 0, 1, 1]
    tags = [
        (33550, "d", 3, (step, step, 0.0), False),
        (33922, "d", 6, (0.0, 0.0, 0.0, 11.0, 49.5, 0.0), False),
        (34735, "H", len(keys), keys, False),
        (42113, "s", 0, "-9999", False),
    ]
    tifffile.imwrite(tmp_path / "dem.tif", data, extratags=tags)
    projected = [1, 1, 0, 1, 1024, 0, 1, 1]  # GTModelType 1 = projected (UTM etc.)
    tifffile.imwrite(tmp_path / "utm.tif", data, extratags=tags[:2] + [(34735, "H", len(projected), projected, False)])
    d = D.DemSource(tmp_path)
    assert len(d.entries) == 1 and any("utm.tif" in m and "projected" in m for m in d.issues)
    la, lo = lat[10] - 0.3 * step, lon[10] + 0.4 * step  # inside the filled nodata block
    assert d.height(la, lo) == pytest.approx(plane(la, lo, 49, 11), abs=1.5)
    assert d.height(lat[20], lon[20]) == pytest.approx(plane(lat[20], lon[20], 49, 11), abs=1.5)
    assert any("5 void posts" in m for m in d.issues)


def test_many_tiles_cell_index(tmp_path):
    """Ten tiles in the folder: each point still finds its own tile, across every border."""
    for la in range(49, 51):
        for lo in range(9, 14):  # the test plane stays above -500 m (plausible terrain) there
            write_hgt(tmp_path, la, lo)
    d = D.DemSource(tmp_path, max_cache_bytes=4 * 1201 * 1201 * 4)
    rng = np.random.default_rng(2)
    lat = 49 + 2 * rng.random(300)
    lon = 9 + 5 * rng.random(300)
    lat[:10] = 50.0  # exactly on a tile edge
    lon[10:20] = 12.0
    h = d.lookup(lat, lon)
    assert np.all(np.isfinite(h))
    assert np.max(np.abs(h - plane(lat, lon, 49, 11))) <= 0.5 + 1e-9
    assert d.cached_bytes <= 4 * 1201 * 1201 * 4
