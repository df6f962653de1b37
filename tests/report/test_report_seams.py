"""Splices, gaps and interpolated fills: found, marked in the report, and kept out of the worst stretches.

The rides are made here with the seams at known places (the truth the checks compare with): the
simulated paper route with a hidden 150 W load, cut and re-joined so that the speed steps, and with
20 s of rows removed. On a real trip: TUM TripB02, whose log has two splices bounding 160 s of
linearly interpolated samples (skips naming BIRO_REAL_DATA when the data is absent).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_report_realdata import real_data

from biro_core.diagnose import diagnose
from biro_core.importers import import_ride
from biro_core.model import Model
from biro_core.report import render_report
from biro_core.ride import prepare_ride
from biro_core.seams import MARGIN_S, Seam, find_fills, find_gaps, ride_seams, splices_from_meta, worst_stretches
from biro_core.telemetry import read_telemetry, telemetry_from_columns, write_telemetry

CUT_S, RESUME_S = 200.0, 320.0  # the ride jumps from t=200 s to what the car did at 320 s
GAP_FROM_S, GAP_TO_S = 260.0, 280.0  # rows removed (times after the splice; the ride ends near 386 s)


def test_gaps_are_the_long_steps_of_t() -> None:
    t = np.concatenate([np.arange(0, 50, 0.1), np.arange(62.0, 100, 0.1)])
    assert find_gaps(t) == [Seam("gap", pytest.approx(49.9), 62.0)]
    assert find_gaps(np.arange(0, 100, 0.1)) == []
    t1 = np.arange(0.0, 600.0, 1.0)  # 1 Hz: a 3 s step is under 5 x the median step
    t1[300:] += 2.0
    assert find_gaps(t1) == []
    t1[400:] += 6.0  # 7 s: a gap
    assert [(g.t_start_s, g.t_end_s) for g in find_gaps(t1)] == [(401.0, 408.0)]


def test_fills_are_long_straight_stretches_of_every_power_column() -> None:
    rng = np.random.default_rng(0)
    n = 3000
    t = np.arange(n) * 0.1
    cols = {
        "t_s": t,
        "speed_mps": 8 + rng.normal(0, 0.05, n),
        "battery_voltage_v": 380 + rng.normal(0, 0.2, n),
        "battery_current_a": 30 + rng.normal(0, 2.0, n),
    }
    assert find_fills(cols) == []
    a, b = 1000, 1300  # 30 s filled in on straight lines, as a logger's interpolation does
    cols["battery_current_a"][b] = cols["battery_current_a"][a] + 40.0  # the car accelerates across it
    for name in ("speed_mps", "battery_voltage_v", "battery_current_a"):
        cols[name][a : b + 1] = np.linspace(cols[name][a], cols[name][b], b - a + 1)
    (fill,) = find_fills(cols)
    assert fill.kind == "fill" and fill.t_start_s == pytest.approx(t[a]) and fill.t_end_s == pytest.approx(t[b])
    cols["battery_current_a"][a : b + 1] = 30.0  # a constant current (a parked car's logger) is no fill
    assert find_fills(cols) == []


def test_splices_from_the_metadata_ignore_what_is_not_a_number() -> None:
    assert splices_from_meta({"splices_t_s": "39.3, 199.2,oops,nan"}) == [
        Seam("splice", 39.3, 39.3),
        Seam("splice", 199.2, 199.2),
    ]
    assert splices_from_meta({}) == []
    t = np.arange(0, 100, 0.1)
    assert ride_seams(t, {"splices_t_s": "50,150"}) == [Seam("splice", 50.0, 50.0)]  # 150 s is after the ride


def test_worst_stretches_leave_out_every_window_near_a_seam() -> None:
    t = np.arange(0.0, 300.0, 0.1)
    w = np.full(t.size, 0.1)
    r = np.where((t > 100) & (t < 101), 50_000.0, 100.0) + 10.0 * np.sin(t / 7.0)  # a spike at 100 s
    plain = worst_stretches(t, w, r)
    assert plain[0]["t_start_s"] == 90.0  # the window that holds the spike ranks first without the seam
    seam = Seam("splice", 100.5, 100.5)
    kept = worst_stretches(t, w, r, [seam])
    assert len(kept) == 5
    for s in kept:  # no window within MARGIN_S of the splice (the window 60-90 s ends 10.5 s before it)
        assert s["t_end_s"] < seam.t_start_s - MARGIN_S or s["t_start_s"] > seam.t_end_s + MARGIN_S


@pytest.fixture(scope="module")
def spliced(hidden_aux_csv: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The hidden-load ride cut at CUT_S and resumed with the samples from RESUME_S on (a speed
    step), then 20 s of rows removed: imported with `biro import` (no preset), which must find both."""
    tel = read_telemetry(hidden_aux_csv)
    t = tel.column("t_s")
    keep = (t <= CUT_S) | (t >= RESUME_S)
    cols = {k: v[keep].copy() for k, v in tel.columns.items()}
    cols["t_s"] = np.where(cols["t_s"] >= RESUME_S, cols["t_s"] - (RESUME_S - CUT_S) + 0.1, cols["t_s"])
    hole = (cols["t_s"] > GAP_FROM_S) & (cols["t_s"] < GAP_TO_S)
    cols = {k: v[~hole] for k, v in cols.items()}
    i = int(np.searchsorted(cols["t_s"], CUT_S + 0.05))
    step = abs(cols["speed_mps"][i] - cols["speed_mps"][i - 1])
    assert step > 2.0, f"the cut must leave a speed step no car makes (got {step:.2f} m/s in 0.1 s)"
    raw = tmp_path_factory.mktemp("seams") / "spliced_raw.csv"
    write_telemetry(raw, telemetry_from_columns(cols, dict(tel.meta)))
    res = import_ride(raw)
    out = raw.with_name("spliced.csv")
    write_telemetry(out, res.telemetry)
    return out, {"notes": res.notes, "splice_t": float(cols["t_s"][i]), "meta": res.telemetry.meta}


def test_the_importer_writes_the_splice_and_the_gap_to_the_metadata(spliced) -> None:
    _path, info = spliced
    meta = info["meta"]
    assert [float(x) for x in meta["splices_t_s"].split(",")] == [pytest.approx(info["splice_t"], abs=0.05)]
    (gap,) = meta["gaps_t_s"].split(",")
    a, b = (float(x) for x in gap.split("-"))
    assert a == pytest.approx(GAP_FROM_S, abs=0.15) and b == pytest.approx(GAP_TO_S, abs=0.15)
    assert any("splice" in n for n in info["notes"]) and any("gap" in n for n in info["notes"])


def test_report_marks_the_seams_and_ranks_none_of_them(spliced) -> None:
    path, info = spliced
    tel = read_telemetry(path)  # the metadata went through the CSV: contract §1 keeps unknown keys
    model = Model("biro")
    d = diagnose(prepare_ride(tel, model.profile), model)
    seams = d.failures["seams"]
    kinds = sorted(s["kind"] for s in seams)
    assert kinds == ["gap", "splice"], seams
    splice_t = info["splice_t"]
    for w in d.failures["worst_stretches"]:
        assert not (w["t_start_s"] <= splice_t + MARGIN_S and w["t_end_s"] >= splice_t - MARGIN_S), w
        assert not (w["t_start_s"] <= GAP_TO_S + MARGIN_S and w["t_end_s"] >= GAP_FROM_S - MARGIN_S), w
    # without the seams the splice is what the ranking would show first: the exclusion does something
    ride = d.ride
    r = ride.measured_power - d.modeled_power
    plain = worst_stretches(ride.inputs.t_s, ride.weights, r)
    assert plain[0]["t_start_s"] <= splice_t <= plain[0]["t_end_s"]
    page = render_report(d)
    note = re.search(r"<p class='muted' id='seams'>(.*?)</p>", page)
    assert note, "the report does not say where the seams are"
    assert f"{splice_t:.1f} s" in note.group(1) and "1 splice" in note.group(1) and "1 gap" in note.group(1)
    assert "are not ranked" in page


@pytest.mark.realdata
def test_real_tum_trip_with_splices(tmp_path: Path) -> None:
    root = real_data()
    trip = root / "bmw_i3_tum" / "TripB02.csv.gz" if root else None
    if trip is None or not trip.exists():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (needs bmw_i3_tum/TripB02)")
    csv, js, page = tmp_path / "b02.csv", tmp_path / "b02.json", tmp_path / "b02.html"
    run = [sys.executable, "-m", "biro_core.cli"]
    res = subprocess.run([*run, "import", trip, "--preset", "tum-bmw-i3", "--csv", csv], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "2 splice(s)" in res.stderr and "filled in on straight lines" in res.stderr
    res = subprocess.run([*run, "diagnose", csv, "--json", js, "--report", page], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    failures = json.loads(js.read_text())["failures"]
    # truth from the raw log: the speed steps 16.0 -> 5.2 km/h at 39.3 s and 35.2 -> 0.0 km/h at 199.2 s
    spl = sorted(s["t_start_s"] for s in failures["seams"] if s["kind"] == "splice")
    assert spl == [39.3, 199.2]
    (fill,) = [s for s in failures["seams"] if s["kind"] == "fill"]
    assert fill["t_start_s"] == pytest.approx(39.3, abs=0.2) and fill["t_end_s"] == pytest.approx(199.1, abs=0.2)
    assert failures["worst_stretches"], "no worst stretches left"
    for w in failures["worst_stretches"]:  # before, 180-210 s (the second splice) ranked first
        assert w["t_start_s"] > 199.2 + MARGIN_S or w["t_end_s"] < 39.3 - MARGIN_S, w
    text = page.read_text(encoding="utf-8")
    assert "id='seams'" in text and "2 splice(s)" in text and "39.3 s, 199.2 s" in text
