"""`biro import` on the real files (TUM BMW i3, LeafSpy) and on small synthetic logs."""

from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from biro_core.cli import main
from biro_core.errors import BiroInputError
from biro_core.importers import KEPT, import_ride, parked_standby_draw, parse_map
from biro_core.telemetry import read_telemetry

ROOT = Path(__file__).resolve().parents[2]
TUM_TRIPS = [f"TripA{i:02d}" for i in range(1, 17)] + [
    f"TripB{i:02d}" for i in (2, 3, 5, 6, 11, 13, 16, 17, 18, 19, 20)
]


def _data() -> Path:
    env = os.environ.get("BIRO_REAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data"
    if not (base / "bmw_i3_tum").is_dir():
        pytest.skip(f"real data absent: set BIRO_REAL_DATA (looked in {base})")
    return base


def _overview(base: Path) -> dict[str, tuple]:
    openpyxl = pytest.importorskip("openpyxl")
    wb = openpyxl.load_workbook(base / "bmw_i3_tum" / "Overview.xlsx", read_only=True, data_only=True)
    rows = list(wb.worksheets[0].iter_rows(values_only=True))
    head = list(rows[0])
    i_soc0, i_soc1 = head.index("Battery State of Charge (Start)"), head.index("Battery State of Charge (End)")
    i_dist = head.index("Distance [km]")
    return {r[0]: (float(r[i_soc0]), float(r[i_soc1]), float(r[i_dist])) for r in rows[1:] if r[0]}


@pytest.mark.realdata
def test_all_27_tum_trips_import_and_match_the_overview() -> None:
    base = _data()
    ov = _overview(base)
    for trip in TUM_TRIPS:
        res = import_ride(base / "bmw_i3_tum" / f"{trip}.csv.gz", "tum-bmw-i3")
        tel = res.telemetry
        assert len(tel) > 3000, trip
        assert tel.meta["vehicle"] == "bmw_i3" and tel.meta["ride_id"] == trip
        assert tel.crew_mass_kg == 80.0 and "crew_mass_source" in tel.meta
        t, v = tel.column("t_s"), tel.column("speed_mps")
        # independent truth: the dataset's own overview (distance, SOC at start and end)
        soc0, soc1, dist_km = ov[trip]
        assert np.trapezoid(v, t) / 1000 == pytest.approx(dist_km, rel=0.02), trip
        soc = tel.column("soc_pct")
        soc = soc[np.isfinite(soc)]  # B trips log SoC as empty cells near the end
        assert soc[0] == pytest.approx(100 * soc0, abs=1.5), trip  # A01: 86.9 vs 86.3
        if trip != "TripA16":  # the overview says 51.5 % at the end; the log ends at 46.8 %
            assert soc[-1] == pytest.approx(100 * soc1, abs=1.5), trip  # A01: 81.5 vs 80.3
        # a BMW i3 (60 Ah, ~360 V) consumes 8-35 kWh/100 km
        e_kwh = np.trapezoid(tel.column("battery_voltage_v") * tel.column("battery_current_a"), t) / 3.6e6
        assert 0.08 < e_kwh / dist_km < 0.35, (trip, e_kwh, dist_km)
        assert "aux_source" in tel.meta


@pytest.mark.realdata
def test_trip_a01_energy_signs_and_aux_source(tmp_path: Path) -> None:
    base = _data()
    out = tmp_path / "a01.csv"
    src = base / "bmw_i3_tum" / "TripA01.csv.gz"
    assert main(["import", str(src), "--preset", "tum-bmw-i3", "--csv", str(out)]) == 0
    tel = read_telemetry(out)
    assert tel.issues == []
    t = tel.column("t_s")
    e_kwh = np.trapezoid(tel.column("battery_voltage_v") * tel.column("battery_current_a"), t) / 3.6e6
    assert 0.5 < e_kwh < 3.0  # 1.29 kWh for 7.4 km
    # discharge positive while accelerating, negative while recuperating
    v = tel.column("speed_mps")
    a = np.gradient(v, t)
    i = tel.column("battery_current_a")
    moving = v > 3.0
    assert np.median(i[moving & (a > 0.8)]) > 30.0
    assert np.median(i[moving & (a < -0.8)]) < -5.0
    assert tel.meta["aux_source"] == "Heating Power LIN [W] + AirCon Power [kW]"
    assert tel.has("aux_power_w") and tel.has("elevation_m") and tel.has("ambient_temp_c")
    assert tel.meta["start_utc"] == "2019-06-25T11:21:14+00:00"  # 13:21:14 CEST in the overview


@pytest.mark.realdata
def test_summer_can_heating_left_out_where_implausible() -> None:
    """CAN heating is dropped where it leaves the car's standby draw (battery − heating − A/C while
    parked) below 300 W; everywhere else that standby draw stays ≥ 300 W."""
    base = _data()
    dropped = {"TripA03", "TripA05", "TripA06", "TripA07", "TripA08", "TripA09", "TripA13", "TripA14", "TripA16"}
    kept = {"TripA04", "TripA10", "TripA11", "TripA12", "TripA15"}
    for trip in TUM_TRIPS:
        tel = import_ride(base / "bmw_i3_tum" / f"{trip}.csv.gz", "tum-bmw-i3").telemetry
        src = tel.meta["aux_source"]
        if trip in dropped:
            assert src.startswith("AirCon Power [kW] only; Heating Power CAN [kW] left out: parked "), (trip, src)
            assert "standby draw" in src and "< 300 W" in src, (trip, src)
        elif trip in kept:
            assert src == "Heating Power CAN [kW] + AirCon Power [kW]", (trip, src)
        else:  # A01, A02 and all B trips log LIN heating, preferred unchanged
            assert src.startswith("Heating Power LIN [W]"), (trip, src)
        parked_s, bat_w, aux_w = parked_standby_draw(tel)  # its numbers: the synthetic test below
        if parked_s > 0:  # quoted in docs/real-data.md §0 (pytest tests/importers -s -k can_heating)
            print(f"{trip}: parked {parked_s:.0f} s, battery {bat_w:.0f} W, standby draw {bat_w - aux_w:.0f} W "
                  f"({src.split(';')[0]})")
        if tel.has("aux_power_w") and parked_s >= 10.0 and trip not in dropped:
            assert bat_w - aux_w >= 300.0, (trip, bat_w, aux_w)
    tel = import_ride(base / "bmw_i3_tum" / "TripB05.csv.gz", "tum-bmw-i3", aux=False).telemetry
    assert not tel.has("aux_power_w") and "--no-aux" in tel.meta["aux_source"]


@pytest.mark.realdata
def test_tum_longitudinal_acceleration_is_mapped_positive_forward() -> None:
    """`Longitudinal Acceleration [m/s^2]` -> accel_long_mps2, following dv/dt while driving."""
    base = _data()
    tel = import_ride(base / "bmw_i3_tum" / "TripA01.csv.gz", "tum-bmw-i3").telemetry
    a = tel.column("accel_long_mps2")
    assert np.isfinite(a).all()
    t, v = tel.column("t_s"), tel.column("speed_mps")
    moving = v > 3.0
    assert np.corrcoef(a[moving], np.gradient(v, t)[moving])[0, 1] > 0.9  # measured 0.97


@pytest.mark.realdata
def test_b02_splices_and_bad_throttle_reported(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    base = _data()
    out = tmp_path / "b02.csv"
    src = base / "bmw_i3_tum" / "TripB02.csv.gz"
    assert main(["import", str(src), "--preset", "tum-bmw-i3", "--csv", str(out)]) == 0
    err = capsys.readouterr().err
    assert "2 splice(s)" in err and "t=39.3 s" in err and "t=199.2 s" in err
    assert "emptied 489 cell(s)" in err and "line 1505" in err and "Throttle [%]" in err
    tel = read_telemetry(out)
    assert tel.meta["splices_t_s"] == "39.3,199.2"
    assert len(tel) == 16113  # no row lost for a bad throttle cell
    res = import_ride(base / "bmw_i3_tum" / "TripB02.csv.gz", "tum-bmw-i3")
    assert len(res.telemetry.issues) == 489 and all(i.reason.endswith(KEPT) for i in res.telemetry.issues)


@pytest.mark.realdata
def test_leafspy_trip_units_and_signs(tmp_path: Path) -> None:
    base = _data()
    out = tmp_path / "leaf.csv"
    path = base / "nissan_leaf" / "leafspy_cajon_pass.csv"
    assert main(["import", str(path), "--preset", "leafspy", "--csv", str(out)]) == 0
    tel = read_telemetry(out)
    assert len(tel) == 964 and tel.meta["vehicle"] == "nissan_leaf"
    t = tel.column("t_s")
    assert np.trapezoid(tel.column("speed_mps"), t) / 1000 == pytest.approx(143, rel=0.02)  # "143 km"
    # first row: 34 11.28809 N, -117 25.75793 W, 1932 ft, 68 mph, SOC 869720e-4 %, 77.9 °F
    assert tel.column("lat_deg")[0] == pytest.approx(34 + 11.28809 / 60, abs=1e-7)
    assert tel.column("lon_deg")[0] == pytest.approx(-(117 + 25.75793 / 60), abs=1e-7)
    assert tel.column("gnss_alt_m")[0] == pytest.approx(1932 * 0.3048, abs=0.01)
    assert tel.column("speed_mps")[0] == pytest.approx(68 * 0.44704, abs=1e-3)
    assert tel.column("soc_pct")[0] == pytest.approx(86.972, abs=0.005)  # CSV keeps 2 decimals
    assert tel.column("ambient_temp_c")[0] == pytest.approx((77.9 - 32) / 1.8, abs=0.01)
    # signs: climbing draws current (positive), descending the pass recuperates
    alt = tel.column("gnss_alt_m")
    climb = np.gradient(alt, t)
    i = tel.column("battery_current_a")
    assert np.median(i[climb > 0.5]) > 20 and np.median(i[climb < -0.5]) < np.median(i[climb > 0.5]) - 20
    e_kwh = np.trapezoid(tel.column("battery_voltage_v") * i, t) / 3.6e6
    assert 5 < e_kwh < 40
    assert tel.meta["start_utc"].startswith("2025-06-30T04:09:36")  # 21:09:36 PDT


# --- synthetic logs (no real data needed) ---------------------------------------------------

TUM_HEADER = (
    "Time [s];Velocity [km/h];Elevation [m];Throttle [%];Battery Voltage [V];Battery Current [A];"
    "SoC [%];Heating Power CAN [kW];Heating Power LIN [W];AirCon Power [kW];Ambient Temperature [\xb0C]"
)


def _tum_file(tmp_path: Path, rows: list[str]) -> Path:
    p = tmp_path / "TripZ99.csv.gz"
    p.write_bytes(gzip.compress((TUM_HEADER + "\n" + "\n".join(rows) + "\n").encode("latin-1")))
    return p


def test_tum_conversion_and_reported_rows(tmp_path: Path) -> None:
    rows = [
        "0;0;500;0;390;-2;80;0;0;0.4;21.5",
        "0.1;36;500;20;389;-50;80;0;1000;0.4;21.5",  # 36 km/h, 50 A discharge
        "0.2;36;500;20;389;x;80;0;1000;0.4;21.5",  # unparsable current: row dropped
        "0.3;36;500;20;389;-50;80;0;1000;0.4;21",  # truncated line (cut mid-write): dropped
        "0.25;36;500;20;389;-50;80;0;1000;0.4;",  # empty optional cell: kept, NaN
        "0.4;-5;500;20;389;-50;80;0;1000;0.4;21.5",  # negative speed: dropped
        "0.5;36;500;250;389;30;80;0;1000;0.4;21.5",  # throttle 250 %: cell emptied, row kept
        "0.45;36;500;20;389;-50;80;0;1000;0.4;21.5",  # time goes backwards: dropped
    ]
    rows[3] = rows[3][: rows[3].rindex(";")]  # the truncated line has one field fewer
    res = import_ride(_tum_file(tmp_path, rows), "tum-bmw-i3")
    tel = res.telemetry
    np.testing.assert_allclose(tel.column("t_s"), [0, 0.1, 0.25, 0.5])
    np.testing.assert_allclose(tel.column("speed_mps"), [0, 10, 10, 10])
    np.testing.assert_allclose(tel.column("battery_current_a"), [2, 50, 50, -30])  # flipped
    np.testing.assert_allclose(tel.column("aux_power_w"), [400, 1400, 1400, 1400])  # LIN W + A/C kW
    assert np.isnan(tel.column("accel_pedal")[3]) and np.isnan(tel.column("ambient_temp_c")[2])
    got = {(i.line, i.column.split(" (")[0]) for i in tel.issues}
    assert got == {(4, "Battery Current [A]"), (5, "*"), (7, "Velocity [km/h]"), (8, "Throttle [%]"), (9, "Time [s]")}
    assert any(n.startswith("dropped 4 row(s)") for n in res.notes)
    assert any(n.startswith("emptied 1 cell(s)") for n in res.notes)
    assert tel.meta["crew_mass_source"].startswith("default 80 kg (no Overview.xlsx")


def test_generic_map_and_bad_map_entries(tmp_path: Path) -> None:
    p = tmp_path / "log.csv"
    p.write_text("time_ms,v_mph,U,I_neg,T_F\n0,0,48,0,50\n1000,10,47.5,-20,50\n2000,20,47,-40,50\n")
    res = import_ride(
        p,
        None,
        ["time_ms=t_ms", "v_mph=speed_mph", "U=battery_voltage_v", "I_neg=current_a_neg", "T_F=temp_f"],
    )
    tel = res.telemetry
    np.testing.assert_allclose(tel.column("t_s"), [0, 1, 2])
    np.testing.assert_allclose(tel.column("speed_mps"), [0, 4.4704, 8.9408])
    np.testing.assert_allclose(tel.column("battery_current_a"), [0, 20, 40])
    np.testing.assert_allclose(tel.column("ambient_temp_c"), 10.0)
    with pytest.raises(BiroInputError, match="unknown destination"):
        parse_map(["a=speed_furlongs"])
    with pytest.raises(BiroInputError, match="expected 'SOURCE COLUMN=DEST_UNIT'"):
        parse_map(["nonsense"])
    with pytest.raises(BiroInputError, match="no column 'nope'"):
        import_ride(p, None, ["nope=speed_kmh"])
    with pytest.raises(BiroInputError, match="required column"):
        import_ride(p, None, ["v_mph=speed_mph"])


def test_cli_exit_2_on_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["import", str(tmp_path / "none.csv"), "--preset", "leafspy", "--csv", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.csv" in err[0]


def test_truncated_tum_gzip_and_import_counts_in_metadata(tmp_path: Path) -> None:
    rows = [f"{k / 10:.1f};36;500;20;389;-50;80;0;1000;0.4;21.5" for k in range(3000)]
    p = _tum_file(tmp_path, rows)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    res = import_ride(p, "tum-bmw-i3")
    tel = res.telemetry
    assert 100 < len(tel) < 3000
    np.testing.assert_allclose(tel.column("t_s"), np.arange(len(tel)) / 10)
    np.testing.assert_allclose(tel.column("ambient_temp_c"), 21.5)  # no half-written last cell
    assert [i.reason for i in tel.issues] in ([], ["incomplete last line of a truncated gzip file"])
    assert tel.meta["import_dropped_rows"] == str(len(tel.issues)) and tel.meta["import_emptied_cells"] == "0"


def test_tum_can_heating_standby_rule_and_acceleration(tmp_path: Path) -> None:
    """Parked 20 s at 390 V × 3 A = 1170 W: CAN 1.0 kW + A/C 0.1 kW leaves 70 W standby (dropped),
    CAN 0.4 kW leaves 670 W (kept); the accelerometer is mapped as logged (m/s², forward)."""
    head = (
        "Time [s];Velocity [km/h];Longitudinal Acceleration [m/s^2];Battery Voltage [V];Battery Current [A];"
        "Heating Power CAN [kW];AirCon Power [kW]"
    )
    for can_kw, dropped in ((1.0, True), (0.4, False)):
        rows = [f"{k / 10:.1f};0;0.25;390;-3;{can_kw};0.1" for k in range(201)]
        p = tmp_path / f"TripZ{int(10 * can_kw):02d}.csv.gz"
        p.write_bytes(gzip.compress((head + "\n" + "\n".join(rows) + "\n").encode("latin-1")))
        tel = import_ride(p, "tum-bmw-i3").telemetry
        np.testing.assert_allclose(tel.column("accel_long_mps2"), 0.25)
        parked_s, bat_w, aux_w = parked_standby_draw(tel)
        assert parked_s == pytest.approx(20.0) and bat_w == pytest.approx(1170.0)
        assert aux_w == pytest.approx(100.0 if dropped else 500.0)  # after the check: A/C alone when dropped
        if dropped:
            np.testing.assert_allclose(tel.column("aux_power_w"), 100.0)
            src = tel.meta["aux_source"]
            assert src.startswith("AirCon Power [kW] only; Heating Power CAN [kW] left out: parked 20 s"), src
            assert "battery 1170 W, logged heating + A/C 1100 W, standby draw 70 W < 300 W" in src, src
        else:
            np.testing.assert_allclose(tel.column("aux_power_w"), 500.0)
            assert tel.meta["aux_source"] == "Heating Power CAN [kW] + AirCon Power [kW]"


def test_import_writes_a_filled_stretch_to_the_metadata(tmp_path: Path) -> None:
    """A hole in a log filled by linear interpolation (all of speed, voltage and current on straight
    lines for 40 s while the current rises): reported and written to `fills_t_s`; the noisy rest is not."""
    rng = np.random.default_rng(1)
    n = 1200
    t = np.arange(n) * 0.1
    v = 8 + rng.normal(0, 0.05, n)
    u = 380 + rng.normal(0, 0.2, n)
    i = 30 + rng.normal(0, 2.0, n)
    a, b = 300, 700  # 30.0 .. 70.0 s
    i[b] = i[a] + 25.0
    for x in (v, u, i):
        x[a : b + 1] = np.linspace(x[a], x[b], b - a + 1)
    path = tmp_path / "filled.csv"
    rows = "\n".join(f"{t[k]:.1f},{v[k]:.4f},{u[k]:.3f},{i[k]:.3f}" for k in range(n))
    path.write_text("t_s,speed_mps,battery_voltage_v,battery_current_a\n" + rows + "\n")
    res = import_ride(path)
    assert res.telemetry.meta["fills_t_s"] == "30.0-70.0"
    assert any("filled in on straight lines" in note for note in res.notes)
    assert "splices_t_s" not in res.telemetry.meta and "gaps_t_s" not in res.telemetry.meta
