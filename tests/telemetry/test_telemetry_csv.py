"""Telemetry CSV v1 (contract §1): round trip, every kind of bad row, refusals."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from biro_core.errors import BiroInputError
from biro_core.telemetry import (
    FLOAT_FORMAT,
    REQUIRED,
    parse_telemetry,
    read_telemetry,
    telemetry_from_columns,
    write_telemetry,
)

DATA = Path(__file__).resolve().parents[1] / "data"


def _ride(n: int = 500, dt: float = 0.1) -> dict[str, np.ndarray]:
    t = np.arange(n) * dt
    return {
        "t_s": t,
        "speed_mps": 8.0 * np.abs(np.sin(t / 30.0)),
        "battery_voltage_v": 48.0 - 0.5 * np.sin(t),
        "battery_current_a": 40.0 * np.sin(t / 7.0),  # negative = charging (regen)
        "soc_pct": 80.0 - t / 100.0,
        "pressure_pa": 98_600.0 + 3.0 * np.cos(t / 50.0),
        "ambient_temp_c": np.full(n, -3.25),
        "lat_deg": np.where(np.arange(n) % 10 == 0, 49.8388478 + t * 1e-5, np.nan),
        "lon_deg": np.where(np.arange(n) % 10 == 0, 18.1391908 + t * 1e-5, np.nan),
        "heading_deg": np.mod(t * 3.0, 360.0),
    }


def test_round_trip_keeps_values_to_the_written_precision(tmp_path: Path) -> None:
    cols = _ride()
    cols["wheel_rpm"] = np.linspace(0, 300, 500)  # unknown numeric column
    tel = telemetry_from_columns(cols, {"vehicle": "biro", "crew_mass_kg": "160", "ride_id": "r1"})
    out = tmp_path / "ride.csv"
    write_telemetry(out, tel)
    lines = out.read_text().splitlines()
    assert lines[0] == "# biro-telemetry: 1"
    back = read_telemetry(out)
    assert back.issues == []
    assert len(back) == 500
    assert back.meta["ride_id"] == "r1"
    assert back.crew_mass_kg == 160.0
    assert back.extra_columns == ["wheel_rpm"]
    for name, arr in cols.items():
        decimals = int(FLOAT_FORMAT.get(name, "%.3f")[2:-1]) if name in FLOAT_FORMAT else 6
        got = back.column(name)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(arr), err_msg=name)
        ok = ~np.isnan(arr)
        assert np.max(np.abs(got[ok] - arr[ok])) <= 0.5 * 10.0**-decimals * 1.0001 + 1e-12, name
    # NaN is an empty cell, not the text 'nan'
    assert ",nan" not in out.read_text()
    assert back.duration_s == pytest.approx(49.9)


def test_defaults_filled_by_accessors(tmp_path: Path) -> None:
    p = tmp_path / "min.csv"
    p.write_text("t_s,speed_mps,battery_voltage_v,battery_current_a\n0,0,48.2,0.8\n1,1.5,48.1,12\n")
    tel = read_telemetry(p)
    assert tel.vehicle == "biro" and tel.crew_mass_kg == 80.0
    assert tel.has("speed_mps") and not tel.has("soc_pct")
    with pytest.raises(BiroInputError, match="soc_pct"):
        tel.column("soc_pct")


def test_each_bad_row_is_reported_with_line_column_value_and_good_rows_kept() -> None:
    tel = read_telemetry(DATA / "telemetry_bad_rows.csv")
    got = {(i.line, i.column, i.value) for i in tel.issues}
    expected = {
        (9, "speed_mps", "-0.5"),
        (10, "battery_voltage_v", "0"),
        (11, "battery_current_a", "2500"),
        (12, "soc_pct", "101"),
        (13, "ambient_temp_c", "nan"),
        (14, "lat_deg", "91"),
        (15, "pdop", "-1"),
        (16, "accel_pedal", "1.5"),
        (17, "battery_current_a", "1O.5"),
        (19, "t_s", "0.95"),
        (20, "ambient_temp_c", "inf"),
        (22, "battery_current_a", ""),
        (24, "*", "1.4,1.400,48.06,10.0"),
    }
    assert got == expected
    reasons = {i.line: i.reason for i in tel.issues}
    assert "impossible" in reasons[9] and "not a number" in reasons[17]
    assert "backwards" in reasons[19] and "fields" in reasons[24] and "missing" in reasons[22]
    # the good rows, in order; equal times (line 18 and 21, both t = 1.0) are allowed
    np.testing.assert_allclose(tel.column("t_s"), [0.0, 0.1, 1.0, 1.0, 1.3])
    np.testing.assert_allclose(tel.column("speed_mps"), [0.0, 0.5, 0.5, 0.5, 1.3])
    # empty optional cells are missing values, not issues
    assert np.isnan(tel.column("lat_deg")[1:]).all() and tel.column("lat_deg")[0] == 49.8388478
    # unknown keys and columns are kept
    assert tel.meta["logger"] == "datalogger-v2" and tel.crew_mass_kg == 160.0
    assert tel.extra_columns == ["firmware"] and tel.extra_text["firmware"] == ["a1", "a1", "b2", "a1", "a1"]


def test_text_extra_column_survives_round_trip(tmp_path: Path) -> None:
    tel = read_telemetry(DATA / "telemetry_bad_rows.csv")
    out = tmp_path / "again.csv"
    write_telemetry(out, tel)
    back = read_telemetry(out)
    assert back.extra_text["firmware"] == tel.extra_text["firmware"] and back.issues == []


def test_missing_required_columns_named_with_file(tmp_path: Path) -> None:
    p = tmp_path / "nocurrent.csv"
    p.write_text("# vehicle: biro\nt_s,speed_mps,voltage\n0,0,48\n")
    with pytest.raises(BiroInputError) as exc:
        read_telemetry(p)
    msg = str(exc.value)
    assert "battery_voltage_v" in msg and "battery_current_a" in msg and str(p) in msg
    assert "t_s" not in msg.split("(")[0]


@pytest.mark.parametrize(
    "text, needle",
    [
        ("", "no header"),
        ("# biro-telemetry: 1\n# vehicle: biro\n", "no header"),
        ("t_s,speed_mps,battery_voltage_v,battery_current_a\n", "no usable data rows"),
        ("t_s,speed_mps,battery_voltage_v,battery_current_a\n0,-1,48,1\n", "no usable data rows"),
        ("# biro-telemetry: 2\nt_s,speed_mps,battery_voltage_v,battery_current_a\n0,1,48,1\n", "version"),
        (
            "# crew_mass_kg: heavy\nt_s,speed_mps,battery_voltage_v,battery_current_a\n0,1,48,1\n",
            "crew_mass_kg",
        ),
        ("t_s,speed_mps,t_s,battery_voltage_v,battery_current_a\n0,1,0,48,1\n", "twice"),
    ],
)
def test_unusable_files_refused(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "x.csv"
    p.write_text(text)
    with pytest.raises(BiroInputError, match=needle):
        read_telemetry(p)


def test_missing_file_is_input_error(tmp_path: Path) -> None:
    with pytest.raises(BiroInputError, match="not found"):
        read_telemetry(tmp_path / "nope.csv")


def test_gzip_crlf_and_spaces_accepted(tmp_path: Path) -> None:
    text = (
        "# vehicle: biro\r\nt_s, speed_mps ,battery_voltage_v,battery_current_a\r\n"
        "0, 1.5 ,48.2,3\r\n1,2,48.1,-4\r\n"
    )
    p = tmp_path / "r.csv.gz"
    p.write_bytes(gzip.compress(text.encode()))
    tel = read_telemetry(p)
    np.testing.assert_allclose(tel.column("speed_mps"), [1.5, 2.0])
    np.testing.assert_allclose(tel.column("battery_current_a"), [3.0, -4.0])


def test_from_columns_validates_like_the_reader() -> None:
    cols = _ride(20)
    cols["speed_mps"][3] = -1.0
    cols["battery_current_a"][5] = np.inf
    tel = telemetry_from_columns(cols, line_numbers=np.arange(100, 120))
    assert [(i.line, i.column) for i in tel.issues] == [(103, "speed_mps"), (105, "battery_current_a")]
    assert len(tel) == 18
    with pytest.raises(BiroInputError, match="battery_current_a"):
        telemetry_from_columns({k: cols[k] for k in REQUIRED[:3]})
    with pytest.raises(BiroInputError, match="values"):
        telemetry_from_columns({**cols, "soc_pct": np.zeros(3)})


def test_irregular_sampling_and_garbled_rows_do_not_lose_good_rows() -> None:
    rng = np.random.default_rng(7)
    dt = rng.uniform(0.01, 1.0, 300)  # 1..100 Hz
    t = np.cumsum(dt)
    body = [f"{ti:.3f},{1.0 + i % 5:.3f},48.00,{i - 150:.2f}" for i, ti in enumerate(t)]
    body[100] = "\x00\x7f garbage ,,"  # garbled line
    text = "t_s,speed_mps,battery_voltage_v,battery_current_a\n" + "\n".join(body) + "\n"
    tel = parse_telemetry(text, source="irregular")
    assert len(tel) == 299 and [i.line for i in tel.issues] == [102]
    np.testing.assert_allclose(tel.column("t_s"), np.delete(np.round(t, 3), 100))


def test_hour_at_10hz_round_trip(tmp_path: Path) -> None:
    """Size check (the speed figure is in bench/bench_telemetry_io.py)."""
    n = 36_000
    cols = _ride(n)
    p = tmp_path / "hour.csv"
    write_telemetry(p, telemetry_from_columns(cols))
    tel = read_telemetry(p)
    assert len(tel) == n and tel.issues == []
    assert tel.duration_s == pytest.approx(3599.9)


def test_clock_glitch_costs_only_the_glitched_rows() -> None:
    n = 2000
    t = np.arange(n) * 0.1
    t[100] = 1.0e6  # one time stamp far ahead
    t[500:502] = [9.0e5, 9.5e5]  # two in a row
    body = "\n".join(f"{x:.3f},1.000,48.00,1.00" for x in t)
    tel = parse_telemetry("t_s,speed_mps,battery_voltage_v,battery_current_a\n" + body + "\n", "glitch")
    assert len(tel) == n - 3
    assert [i.line for i in tel.issues] == [102, 502, 503]
    assert all("ahead" in i.reason for i in tel.issues)
    # a clock reset late in the ride: the rows before it stay, those after are reported
    t2 = np.concatenate([np.arange(50.0), np.arange(5.0)])
    body2 = "\n".join(f"{x:.3f},1.000,48.00,1.00" for x in t2)
    tel2 = parse_telemetry("t_s,speed_mps,battery_voltage_v,battery_current_a\n" + body2 + "\n", "reset")
    np.testing.assert_array_equal(tel2.column("t_s"), np.arange(50.0))
    assert len(tel2.issues) == 5 and all("backwards" in i.reason for i in tel2.issues)


def test_truncated_gzip_keeps_complete_rows_and_reports_the_cut_line(tmp_path: Path) -> None:
    body = "".join(f"{i * 0.1:.3f},1.250,48.00,{i % 7:.2f}\n" for i in range(5000))
    data = gzip.compress(("t_s,speed_mps,battery_voltage_v,battery_current_a\n" + body).encode())
    p = tmp_path / "cut.csv.gz"
    p.write_bytes(data[: int(len(data) * 0.6)])  # the logger lost power
    tel = read_telemetry(p)
    assert 1000 < len(tel) < 5000
    # every kept row is complete and exact
    np.testing.assert_allclose(tel.column("t_s"), np.arange(len(tel)) * 0.1, atol=1e-9)
    np.testing.assert_allclose(tel.column("battery_current_a"), np.arange(len(tel)) % 7)
    assert len(tel.issues) <= 1 and all("truncated gzip" in i.reason for i in tel.issues)
    if tel.issues:
        assert tel.issues[0].line == len(tel) + 2
    p.write_bytes(b"\x1f\x8b" + b"\x00" * 20)
    with pytest.raises(BiroInputError, match="damaged gzip"):
        read_telemetry(p)


def test_quoted_header_and_cells_from_a_spreadsheet() -> None:
    text = '"t_s","speed_mps","battery_voltage_v","battery_current_a","note"\n0,"1.5",48,1,"ok"\n1,2,48,"-3",x\n'
    tel = parse_telemetry(text, "quoted")
    np.testing.assert_allclose(tel.column("speed_mps"), [1.5, 2.0])
    np.testing.assert_allclose(tel.column("battery_current_a"), [1.0, -3.0])
    assert tel.extra_text["note"] == ["ok", "x"] and tel.issues == []


def test_mostly_clean_file_takes_the_mixed_path_with_the_same_verdicts() -> None:
    """Without the text column, the clean lines go through the C parser and only the bad ones
    cell by cell; the verdicts must equal those of the all-cells path."""
    full = read_telemetry(DATA / "telemetry_bad_rows.csv")
    lines = (DATA / "telemetry_bad_rows.csv").read_text().splitlines()
    cut = [ln if ln.startswith("#") or ln.count(",") < 13 else ln.rsplit(",", 1)[0] for ln in lines]
    pad = [f"{2.0 + k * 0.1:.1f},1.000,48.00,1.00,77.0,98000.0,5.0,,,,,0.1,0.0" for k in range(40)]
    tel = parse_telemetry("\n".join(cut + pad) + "\n", "mixed")
    assert [(i.line, i.column, i.value) for i in tel.issues] == [(i.line, i.column, i.value) for i in full.issues]
    np.testing.assert_allclose(tel.column("t_s")[:5], full.column("t_s"))
    assert len(tel) == 5 + 40 and tel.extra_columns == []


def test_refusal_quotes_a_header_without_its_control_bytes(tmp_path: Path) -> None:
    bad = tmp_path / "escape.csv"
    bad.write_text("t_s,\x1b[2Jspeed\x07\n0,1\n", encoding="utf-8")
    with pytest.raises(BiroInputError) as exc:
        read_telemetry(bad)
    msg = str(exc.value)
    assert "missing required column" in msg and "\\x1b[2Jspeed\\x07" in msg
    assert not any(ord(c) < 32 for c in msg)


def test_writing_onto_a_folder_names_the_folder(tmp_path: Path) -> None:
    tel = telemetry_from_columns({"t_s": np.arange(3.0), "speed_mps": np.ones(3), "battery_voltage_v": np.full(3, 48.0),
                                  "battery_current_a": np.ones(3)}, {})
    with pytest.raises(BiroInputError, match="it is a folder"):
        write_telemetry(tmp_path, tel)
    assert list(tmp_path.iterdir()) == []
