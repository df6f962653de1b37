"""Paper Table 2: the fit recovers the contract's reference values; the misprints are reported."""

import pytest

from biro_core.errors import BiroInputError
from biro_core.profile import load_profile
from biro_core.table2 import TABLE2_PATH, ingest_table2


def test_fit_within_5_percent_of_contract():
    res = ingest_table2()
    ref = load_profile("biro")
    assert res.c1 == pytest.approx(ref.effects["motor_losses"]["c1_w_s_per_rad"], rel=0.05)
    assert res.c2 == pytest.approx(ref.effects["motor_losses"]["c2_w_per_nm2"], rel=0.05)
    assert res.r_i_ohm == pytest.approx(ref.effects["battery_resistance"]["r_i_ohm"], rel=0.05)


def test_recomputed_efficiency_from_raw_columns():
    res = ingest_table2()
    # row 1: 15 km/h, 100 N, 44.65 V, 23 A -> (F·v + m·g·C_r·v) / (U·I)
    v = 15 / 3.6
    expected = (100 * v + 449 * 9.81 * 0.02 * v) / (44.65 * 23)
    assert res.efficiency[0] == pytest.approx(expected, rel=1e-12)
    assert 0.6 < res.efficiency.min() and res.efficiency.max() < 0.9


def test_inconsistencies_are_reported():
    res = ingest_table2()
    assert any("P_v_kw repeats P_e_kw" in n for n in res.column_notes)
    assert any(n.startswith("mu_mm") for n in res.column_notes)
    row_505 = [d for d in res.disagreements if d._v == "25" and d._f == "505"]
    cols = {d.column: d for d in row_505}
    assert "misprint" in cols["P_e_kw"].note and cols["P_e_kw"].printed == "05.03"
    assert cols["P_mm_kw"].printed == "11.07" and cols["P_mm_kw"].expected == pytest.approx(0.908, abs=0.01)
    assert "row 11 (v = 25 km/h, F = 505 N" in res.report()


def test_bad_table_names_line_and_column(tmp_path):
    text = TABLE2_PATH.read_text().replace("44.52", "4x.52")
    bad = tmp_path / "t.csv"
    bad.write_text(text)
    with pytest.raises(BiroInputError, match=r"line \d+, column U_b_v: '4x.52'"):
        ingest_table2(bad)
    short = tmp_path / "s.csv"
    short.write_text("v_kmh,F_n\n15,100\n")
    with pytest.raises(BiroInputError, match="missing column"):
        ingest_table2(short)


def test_non_utf8_or_binary_table_is_one_line(tmp_path):
    latin = tmp_path / "t.csv"
    latin.write_bytes(TABLE2_PATH.read_bytes() + "# Größe\n".encode("latin-1"))
    with pytest.raises(BiroInputError, match="not UTF-8 text"):
        ingest_table2(latin)
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\x00\x1b[2J" * 10)
    with pytest.raises(BiroInputError, match="binary"):
        ingest_table2(binary)


def test_table2_wheel_radius_is_the_profiles():
    r = load_profile("biro").vehicle["wheel_radius_m"]
    default, given, other = ingest_table2(), ingest_table2(wheel_radius_m=r), ingest_table2(wheel_radius_m=1.1 * r)
    assert (default.c1, default.c2) == (given.c1, given.c2)
    assert default.c1 != pytest.approx(other.c1, rel=1e-3)
