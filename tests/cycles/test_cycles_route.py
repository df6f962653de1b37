"""Drive cycles and the recreated paper route (contract §4 CYCLE)."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from biro_core.cycles import (
    ECE15_OPERATIONS,
    KMH,
    PAPER_DRIVING,
    ece15,
    load_cycle,
    paper_stops,
    read_cycle_csv,
)
from biro_core.errors import BiroInputError
from biro_core.geo import EARTH_RADIUS_M
from biro_core.route import (
    PAPER_EVENTS,
    PAPER_START_LAT,
    PAPER_START_LON,
    Route,
    flat_route,
    paper_route,
    total_climb_m,
)

# --- ECE-15 ---------------------------------------------------------------------------------


def test_ece15_definition_duration_distance_and_accelerations() -> None:
    c = ece15()
    assert c.duration_s == 195.0 and c.t_s.size == 196
    # the regulation's theoretical distance is 1013 m; the piecewise-linear trace gives 1014.6
    assert c.distance_m == pytest.approx(1013.0, rel=0.005)
    assert c.speed_mps.max() == pytest.approx(50 * KMH)
    a = np.diff(c.speed_mps)
    # the steepest operation of the definition is 1.04 m/s² (0 -> 15 km/h in 4 s)
    assert a.max() == pytest.approx(15 * KMH / 4, abs=1e-9)
    assert sum(op[1] for op in ECE15_OPERATIONS) == 195
    idle = np.sum(c.speed_mps[1:] == 0.0)  # 60 s of idling in the definition (11+21+21+7)
    assert 60 <= idle <= 60 + 3  # + the last sample of each deceleration


def test_ece15_against_fastsim_nedc_urban_sample_by_sample(real_data: Callable[[str], Path]) -> None:
    path = real_data("drive_cycles/nedc_urban.csv")
    rows = list(csv.DictReader(path.open()))
    ref = np.array([float(r["cycMps"]) for r in rows])
    assert ref.size == 4 * 195
    mine = ece15().speed_mps
    for k in range(4):
        seg = ref[k * 195 : (k + 1) * 195]
        m = mine[:195]
        diff = np.abs(seg - m)
        # FASTSim's trace ramps a second earlier in places; never more than one second of the
        # steepest ramp (3.75 km/h) apart
        assert diff.max() <= 15 * KMH / 4 + 1e-4, k  # FASTSim rounds to 5 decimals
        # where both are steady (idle or cruise), they agree to the sample
        steady = (np.abs(np.gradient(seg)) < 1e-9) & (np.abs(np.gradient(m)) < 1e-9)
        assert steady.sum() >= 100  # of 195 samples
        assert np.abs(seg[steady] - m[steady]).max() < 1e-4, k
        assert np.trapezoid(seg) == pytest.approx(np.trapezoid(m), rel=0.01)
    # plateau speeds of the definition (km/h) are those of the reference
    plateaus = sorted({round(v * 3.6, 1) for v in ref[np.abs(np.gradient(ref)) < 1e-9]})
    assert plateaus == [0.0, 15.0, 32.0, 35.0, 50.0]


# --- WLTC class 1 ---------------------------------------------------------------------------


def test_wltc1_ships_and_biro_cycles_overrides(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("BIRO_CYCLES", raising=False)
    c = load_cycle("wltc1")  # package data: no ../shared needed
    assert c.name == "wltc1" and c.duration_s == 1611.0
    assert c.speed_mps.max() * 3.6 == pytest.approx(64.4, abs=0.05)
    assert c.distance_m == pytest.approx(11_430, rel=0.005)  # WLTC class 1: 11.43 km
    monkeypatch.setenv("BIRO_CYCLES", str(tmp_path))  # empty folder: falls back to the shipped table
    assert load_cycle("wltc1").duration_s == 1611.0
    (tmp_path / "wltc1.csv").write_text("t_s,speed_mps\n0,0\n1,2\n2,0\n")  # a file there wins
    own = load_cycle("wltc1")
    assert own.name == "wltc1" and own.duration_s == 2.0 and own.distance_m == pytest.approx(2.0)


def test_unknown_cycle_name() -> None:
    with pytest.raises(BiroInputError, match="paper-route, ece15, eudc, nedc, wltc1, wmtc, wmtc1, udds"):
        load_cycle("nedc-typo")


# --- user CSV -------------------------------------------------------------------------------


def _write(tmp_path: Path, text: str, name: str = "c.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_user_csv_with_elevation_builds_route(tmp_path: Path) -> None:
    t = np.arange(0, 61)
    v = np.minimum(t * 0.5, 10.0)
    d = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))))
    z = 100.0 + 0.03 * d  # a constant 3 % climb
    body = "\n".join(f"{a},{b:.3f},{c:.4f}" for a, b, c in zip(t, v, z, strict=True))
    p = _write(tmp_path, "# my cycle\nt_s,speed_mps,elevation_m\n" + body + "\n")
    c = load_cycle(str(p))
    assert c.route is not None and c.notes == []
    assert c.distance_m == pytest.approx(d[-1])
    mid = np.linspace(20, d[-1] - 20, 50)
    np.testing.assert_allclose(c.route.slope_at(mid), 0.03, atol=1e-4)
    np.testing.assert_allclose(c.route.at(mid).elevation_m, 100 + 0.03 * mid, atol=1e-3)


def test_user_csv_fastsim_grade_and_kmh_aliases(tmp_path: Path) -> None:
    p = _write(tmp_path, "cycSecs,cycMps,cycGrade\n0,0,0.02\n1,5,0.02\n2,5,0.02\n3,0,0.02\n")
    c = read_cycle_csv(p)
    np.testing.assert_allclose(c.route.slope_at(np.array([2.0, 5.0])), 0.02, atol=1e-9)
    assert c.route.at(10.0).elevation_m == pytest.approx(0.2)
    q = _write(tmp_path, "time_s,speed_kmh\n0,0\n1,36\n2,36\n", "k.csv")
    np.testing.assert_allclose(read_cycle_csv(q).speed_mps, [0, 10, 10])


@pytest.mark.parametrize(
    "body, needle, line",
    [
        ("0,0\n1,1\n1,2\n", "does not increase", 4),
        ("0,0\n2,1\n1,2\n", "does not increase", 4),
        ("0,0\n1,1\n20,2\n", "gap of 19 s", 4),
        ("0,0\n1,-0.5\n2,2\n", "impossible", 3),
        ("0,0\n1,150\n", "impossible", 3),
        ("0,0\n", "at least 2", None),
    ],
)
def test_user_csv_refusals_name_file_line_column(tmp_path: Path, body: str, needle: str, line: int | None) -> None:
    p = _write(tmp_path, "t_s,speed_mps\n" + body)
    with pytest.raises(BiroInputError) as exc:
        read_cycle_csv(p)
    msg = str(exc.value)
    assert needle in msg and str(p) in msg
    if line is not None:
        assert f"line {line}," in msg and "column" in msg


def test_user_csv_skips_and_notes_bad_rows(tmp_path: Path) -> None:
    p = _write(tmp_path, "t_s,speed_mps,elevation_m\n0,0,5\n1,abc,5\n2,nan,\n3,3,5\n4,-0.004,5\n")
    c = read_cycle_csv(p)
    # rows 3 and 4 skipped; the 3 s hole left is resampled to 1 Hz (noted), -0.004 clipped
    np.testing.assert_allclose(c.t_s, [0, 1, 2, 3, 4])
    np.testing.assert_allclose(c.speed_mps, [0, 1, 2, 3, 0])
    text = " | ".join(c.notes)
    assert "skipped 2 row(s)" in text and "line 3" in text and "line 4" in text and "'abc'" in text
    assert "clipped 1" in text
    q = _write(tmp_path, "t_s,speed_mps\n0,0\n1,1\n", "nohdr.csv")
    q.write_text("time,v\n0,0\n")
    with pytest.raises(BiroInputError, match="no t_s column"):
        read_cycle_csv(q)


def test_user_csv_shifted_and_resampled(tmp_path: Path) -> None:
    p = _write(tmp_path, "t_s,speed_mps\n10,0\n12,2\n14,2\n")
    c = read_cycle_csv(p)
    np.testing.assert_allclose(c.t_s, [0, 1, 2, 3, 4])
    np.testing.assert_allclose(c.speed_mps, [0, 1, 2, 2, 2])
    assert any("shifted" in n for n in c.notes) and any("resampled" in n for n in c.notes)


# --- Route ----------------------------------------------------------------------------------


def test_route_interpolation_clipping_and_heading_wrap() -> None:
    d = np.array([0.0, 100.0, 200.0])
    psi = np.radians([350.0, 10.0, 10.0])  # a turn across north
    r = Route(d, np.array([0.0, 5.0, 5.0]), psi, np.zeros(3), np.zeros(3))
    p = r.at(np.array([-10.0, 50.0, 150.0, 500.0]))
    np.testing.assert_allclose(p.elevation_m, [0.0, 2.5, 5.0, 5.0])
    np.testing.assert_allclose(np.degrees(p.heading_rad), [350.0, 0.0, 10.0, 10.0], atol=1e-9)
    with pytest.raises(BiroInputError, match="increasing"):
        Route(np.array([0.0, 1.0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_flat_route_positions_by_heading() -> None:
    """A level road heading east: zero slope, and its end lies length_m east of the start (one metre
    of latitude is 1/R rad on the IUGG mean sphere; longitude shrinks by cos(latitude))."""
    r = flat_route(1000.0, heading_rad=math.pi / 2, elevation_m=300.0, lat0_deg=50.0, lon0_deg=11.0)
    assert r.length_m == 1000.0 and np.all(r.slope_at(np.array([0.0, 500.0, 1000.0])) == 0.0)
    east = math.radians(r.lon_deg[-1] - 11.0) * EARTH_RADIUS_M * math.cos(math.radians(50.0))
    assert east == pytest.approx(1000.0, abs=1e-6) and r.lat_deg[-1] == pytest.approx(50.0, abs=1e-12)
    assert np.isnan(flat_route(10.0).lat_deg).all()  # no start given: no position


def test_slope_of_a_sine_hill_matches_analytic_derivative() -> None:
    d = np.linspace(0, 2000, 2001)
    z = 5.0 * np.sin(2 * np.pi * d / 1000.0)
    r = Route(d, z, np.zeros_like(d), np.zeros_like(d), np.zeros_like(d))
    exact = 5.0 * 2 * np.pi / 1000.0 * np.cos(2 * np.pi * d / 1000.0)
    # a 20 m moving average attenuates a 1 km wave by sinc(20/1000) ~ 0.9993
    np.testing.assert_allclose(r.slope_at(d), exact, atol=2e-4)
    noisy = Route(d, z + 0.3 * np.cos(d * 2.9), np.zeros_like(d), np.zeros_like(d), np.zeros_like(d))
    raw = np.gradient(z + 0.3 * np.cos(d * 2.9), d)
    assert np.std(noisy.slope_at(d) - exact) < 0.1 * np.std(raw - exact)


def test_paper_route_geometry() -> None:
    r = paper_route()
    assert r.length_m == 2440.0
    assert total_climb_m(r.elevation_m) == pytest.approx(19.0, abs=0.01)
    np.testing.assert_allclose(r.elevation_m, r.elevation_m[::-1], atol=1e-9)  # symmetric about 1220 m
    s = r.slope_at(r.distance_m)
    np.testing.assert_allclose(s, -s[::-1], atol=1e-9)
    assert np.abs(s).max() < 0.06  # a city street
    # start and end at the faculty garage; the return retraces the outbound positions
    assert (r.lat_deg[0], r.lon_deg[0]) == (PAPER_START_LAT, PAPER_START_LON)
    assert r.lat_deg[-1] == pytest.approx(PAPER_START_LAT, abs=1e-9)
    # positions agree with heading x distance (flat earth): step lengths are 1 m
    north = np.radians(np.diff(r.lat_deg)) * EARTH_RADIUS_M
    east = np.radians(np.diff(r.lon_deg)) * EARTH_RADIUS_M * math.cos(math.radians(PAPER_START_LAT))
    step = np.hypot(north, east)
    assert np.all(np.abs(step[:1200] - 1.0) < 1e-3)
    # heading is the direction of motion, on both legs (away from the U-turn)
    track = np.mod(np.arctan2(east, north), 2 * np.pi)
    mid_h = r.at(r.distance_m[:-1] + 0.5).heading_rad
    far = np.abs(r.distance_m[:-1] - 1220) > 20
    err = np.angle(np.exp(1j * (track[far] - mid_h[far])))
    assert np.abs(err).max() < np.radians(1.0)
    # the U-turn turns the heading by 180 degrees in small steps
    assert np.degrees(np.abs(np.diff(np.unwrap(r.heading_rad)))).max() < 15


def _speed_at_distance(c, x: float) -> float:
    d = np.concatenate(([0.0], np.cumsum(0.5 * (c.speed_mps[1:] + c.speed_mps[:-1]) * np.diff(c.t_s))))
    # the slowest speed while passing x (stops at x included)
    near = np.abs(d - x) < 0.5
    return float(c.speed_mps[near].min())


def test_paper_route_target_speed() -> None:
    c = load_cycle("paper-route")
    assert c.route is not None and np.allclose(np.diff(c.t_s), 0.1)
    assert c.distance_m == pytest.approx(2440.0, rel=0.002)
    assert c.speed_mps.max() <= 30 * KMH + 1e-9
    acc = np.diff(c.speed_mps) / np.diff(c.t_s)
    assert acc.max() <= 1.5 and acc.min() >= -1.5
    assert c.speed_mps[0] == 0 and c.speed_mps[-1] == 0
    # three red-light stops with their waiting times, plus start and end at the garage
    stopped = c.speed_mps < 1e-6
    starts = np.flatnonzero(np.diff(stopped.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(stopped.astype(int)) == -1) + 1
    waits = (c.t_s[ends[1:]] - c.t_s[starts[: len(ends) - 1]])
    assert len(starts) == 4  # 3 lights + the final stop in the garage
    np.testing.assert_allclose(sorted(waits[:3]), sorted(w for _d, w in paper_stops()), atol=0.25)
    # slow-downs on both legs: crossings, bump, U-turn, garage
    for x in PAPER_EVENTS.crossings_m:
        for at in (x, 2440 - x):
            assert _speed_at_distance(c, at) <= PAPER_DRIVING.crossing_mps + 1e-6, at
    for at in (PAPER_EVENTS.speed_bump_m, 2440 - PAPER_EVENTS.speed_bump_m):
        assert _speed_at_distance(c, at) == pytest.approx(10 * KMH, abs=0.05)
    assert _speed_at_distance(c, 1220.0) <= PAPER_DRIVING.uturn_mps + 1e-6
    assert _speed_at_distance(c, 30.0) <= PAPER_DRIVING.yard_mps + 1e-6
    # deterministic
    c2 = load_cycle("paper-route")
    np.testing.assert_array_equal(c.speed_mps, c2.speed_mps)
