"""Route files (contract §8): bad rows reported with line, column and value and skipped; the rest used."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.errors import BiroInputError
from biro_core.routefile import parse_route, read_route, route_from_ride, write_route

GOOD = """# biro-route: 1
# vehicle: bmw_i3
# crew_mass_kg: 95
# ambient_temp_c: 4.5
# soc_pct: 82
# start_utc: 2019-01-15T07:42:00Z
distance_m,elevation_m,lat_deg,lon_deg,speed_limit_mps,stop
0.0,519.2,,,13.9,0
100.0,520.2,,,13.9,0
200.0,,,,13.9,1
300.0,523.2,,,,0
"""


def test_metadata_and_columns_as_written() -> None:
    r = parse_route(GOOD)
    assert r.length_m == 300.0
    assert r.vehicle == "bmw_i3" and r.crew_mass_kg == 95.0
    assert r.ambient_temp_c == 4.5 and r.soc_pct == 82.0
    assert r.start_utc is not None and r.start_utc.hour == 7 and r.start_utc.utcoffset().total_seconds() == 0
    assert r.issues == []
    # an empty elevation cell is interpolated along distance, an empty limit stays missing
    assert r.elevation()[2] == pytest.approx(521.7)
    assert np.isnan(r.columns["speed_limit_mps"][3])
    assert list(r.columns["stop"]) == [0, 0, 1, 0]


def test_bad_rows_reported_and_the_rest_used() -> None:
    text = GOOD.replace("100.0,520.2,,,13.9,0", "100.0,abc,,,13.9,0").replace(
        "200.0,,,,13.9,1", "200.0,,,,13.9,1\n150.0,521.0,,,13.9,0\n250.0,522,,,-5,0\n260.0,522,,,13.9,2\n270,1,2"
    )
    r = parse_route(text, source="r.csv")
    found = {(i.line, i.column) for i in r.issues}
    # line numbers are the file's: metadata 1-6, header 7, first data row 8
    assert (9, "elevation_m") in found  # not a number
    assert (11, "distance_m") in found  # goes backwards
    assert (12, "speed_limit_mps") in found  # impossible value
    assert (13, "stop") in found  # stop must be 0 or 1
    assert (14, "*") in found  # wrong number of fields
    bad = [i for i in r.issues if i.line == 9][0]
    assert bad.value == "abc" and "not a number" in bad.reason
    assert list(r.distance_m) == [0.0, 200.0, 300.0]  # the good rows, in order
    assert r.length_m == 300.0


@pytest.mark.parametrize(("text", "needle"), [
    ("", "no header"),
    ("# biro-route: 1\nelevation_m\n1\n", "distance_m"),
    ("distance_m\n5\n10\n", "start at 0"),
    ("distance_m\n0\n", "fewer than 2"),
    ("# biro-route: 2\ndistance_m\n0\n1\n", "version"),
    ("# ambient_temp_c: warm\ndistance_m\n0\n10\n", "ambient_temp_c"),
    ("# soc_pct: 140\ndistance_m\n0\n10\n", "soc_pct"),
])
def test_unusable_routes_are_refused_in_one_line(text: str, needle: str) -> None:
    with pytest.raises(BiroInputError) as exc:
        parse_route(text, source="r.csv")
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_control_bytes_in_a_bad_cell_are_not_echoed() -> None:
    r = parse_route("distance_m,elevation_m\n0,1\n5,\x1b[2J\n10,2\n")
    assert all("\x1b" not in str(i) for i in r.issues) and len(r.distance_m) == 2


def test_write_then_read_gives_the_same_route(tmp_path) -> None:
    r = parse_route(GOOD)
    write_route(tmp_path / "r.csv", r)
    back = read_route(tmp_path / "r.csv")
    assert back.meta["biro-route"] == "1" and back.ambient_temp_c == 4.5
    for name, col in r.columns.items():
        np.testing.assert_allclose(back.columns[name], col, atol=0.01, equal_nan=True)


def test_route_of_a_recorded_ride_has_its_length_and_start_conditions() -> None:
    from virtual import virtual_ride

    tel = virtual_ride(3, length_m=3000.0, temp_c=-2.0)
    r = route_from_ride(tel, stops=True)
    assert r.length_m == pytest.approx(3000.0, rel=0.01)
    assert r.ambient_temp_c == pytest.approx(-2.0) and r.soc_pct == pytest.approx(80.0)
    # the virtual driver stops every 700 m: 4 stop lines inside 3 km
    assert int(np.sum(r.columns["stop"])) == 4
    assert np.ptp(r.elevation()) == pytest.approx(24.0, abs=1.0)


def test_a_ride_s_logged_speed_limit_is_carried_held_along_the_distance() -> None:
    """route_from_ride keeps `speed_limit_mps` so history rides can teach the limits: a limit holds until the
    next sign (held, not interpolated). A route without the column has no limit (has_limit 0), and without
    history it is planned at the town fallback speed, not at a share of a 0 m/s limit."""
    import numpy as np

    from biro_core.predict.speed import FALLBACK_SPEED_MPS, fallback_speeds, segments
    from biro_core.routefile import RouteFile, route_from_ride
    from biro_core.telemetry import telemetry_from_columns

    t = np.arange(0.0, 200.0, 1.0)
    v = np.full(t.size, 10.0)  # 10 m/s: 1990 m
    limit = np.where(t < 100.0, 30 / 3.6, 50 / 3.6)  # the sign at 1000 m of road
    tel = telemetry_from_columns({"t_s": t, "speed_mps": v, "battery_voltage_v": np.full(t.size, 48.0),
                                  "battery_current_a": np.full(t.size, 20.0), "speed_limit_mps": limit},
                                 {"vehicle": "biro", "crew_mass_kg": "80"})
    route = route_from_ride(tel)
    d, lim = route.distance_m, route.column("speed_limit_mps")
    assert np.all(lim[d < 995.0] == 30 / 3.6) and np.all(lim[d >= 1000.0] == 50 / 3.6)
    assert set(np.round(lim * 3.6, 6)) == {30.0, 50.0}  # no value between: not interpolated

    plain = RouteFile(columns={"distance_m": np.linspace(0.0, 2000.0, 21), "elevation_m": np.zeros(21)}, meta={},
                      source="no limits")
    seg = segments(plain)
    assert np.all(seg.features[:, 1] == 0.0)
    assert np.allclose(fallback_speeds(seg, top_speed_mps=12.5), min(FALLBACK_SPEED_MPS, 12.5))
