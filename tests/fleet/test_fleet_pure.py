"""The pure pieces of `biro fleet` (no Dask): change detection, the per-ride fits, hashing, tables, scoring."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from biro_core.commands.simulate import simulated_ride
from biro_core.telemetry import write_telemetry
from biro_fleet.demo import score
from biro_fleet.engine import find_rides
from biro_fleet.history import Flag, car_history, judge_step, merge_flags
from biro_fleet.ride_task import analyse_ride, content_hash
from biro_fleet.tables import CONTRACT_RIDE_COLUMNS, rides_table

BIG = np.full(20, 1e9)  # energy per unit: every step "matters", so the statistics alone decide


def test_step_found_at_its_ride_with_its_size() -> None:
    rng = np.random.default_rng(1)
    for j_true in (4, 9, 15):
        x = 0.032 + 0.0005 * rng.standard_normal(20)
        x[j_true:] += 0.0064  # +20 % C_r
        s = judge_step("c_r", x, BIG, np.ones(20))
        assert s.significant and s.index == j_true
        assert abs(s.change - 0.0064) < 4 * s.se


def test_noise_alone_raises_almost_no_flag() -> None:
    """Gaussian scatter, no change: the rules of biro diagnose keep the false-alarm rate per series < 2 %."""
    rng = np.random.default_rng(2)
    flags = sum(judge_step("c_r", 1 + 0.01 * rng.standard_normal(20), BIG, np.ones(20)).significant
                for _ in range(500))
    assert flags / 500 < 0.02


def test_small_change_that_does_not_matter_is_not_flagged() -> None:
    x = np.r_[np.full(10, 100.0), np.full(10, 101.0)] + 0.01 * np.random.default_rng(3).standard_normal(20)
    s = judge_step("aux_w", x, np.full(20, 300.0), np.full(20, 3.6e5 * 3))  # 1 W × 300 s of a 300 Wh ride
    assert s.delta_bic < -10 and not s.significant and "energy" in s.reason


def test_too_short_a_history_gives_no_step() -> None:
    assert judge_step("c_r", np.ones(5), BIG[:5], np.ones(5)) is None


def _flag(p: str, i: int, z: float) -> Flag:
    return Flag("car", p, p, f"r{i}", None, i, 1.0, 2.0, 1.0, 100.0, z, -20.0, 0.5)


def test_echoes_of_one_change_merge_into_the_surest_flag() -> None:
    kept = merge_flags([_flag("aux_w", 6, 6.7), _flag("loss_scale", 6, 13.4), _flag("r_i_ohm", 14, 50.0)])
    assert [(f.parameter, f.ride_index) for f in kept] == [("loss_scale", 6), ("r_i_ohm", 14)]
    assert kept[0].also and "aux power" in kept[0].also[0]


def test_failed_rides_do_not_break_a_history() -> None:
    rows = [{"vehicle_id": "a", "ride_id": f"r{i:02d}", "start_utc": f"2026-01-{i + 1:02d}T08:00:00+00:00",
             "error": None, "aux_w": 400.0 if i >= 8 else 0.0 + (i % 3), "e_per_aux_w": 300.0, "energy_wh": 100.0}
            for i in range(14)]
    rows[3] = {**rows[3], "error": "broken", "aux_w": None}
    h = car_history("a", rows)
    assert [(f.effect, f.ride_index, f.from_ride_id) for f in h.flags] == [("aux_load", 8, "r08")]


def test_score_counts_found_missed_and_false_flags() -> None:
    truth = {"faults": {"a": {"fault": "heater", "from_ride_index": 8, "from_ride_id": "r08"},
                        "b": {"fault": "battery", "from_ride_index": 5, "from_ride_id": "r05"}},
             "clean": ["c", "d"]}
    s = score(truth, {"a": [_flag("aux_w", 10, 9)], "b": [_flag("r_i_ohm", 9, 9)], "c": [_flag("c_r", 4, 4)]})
    assert [f["vehicle_id"] for f in s["found"]] == ["a"] and s["found"][0]["rides_off"] == 2
    assert [m["vehicle_id"] for m in s["missed"]] == ["b"]
    assert [f["vehicle_id"] for f in s["false_flags"]] == ["c"]


@pytest.fixture(scope="module")
def heater_ride(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A WMTC part-1 ride of a car with a 300 W load hidden and its pack's R_i at 1.3 × the profile's."""
    tel, _sim, car = simulated_ride("wmtc1", ["aux_load:power_w=300", "battery_resistance:r_i_ohm=0.0247"],
                                    dt=0.5, seed=4)
    tel.meta["vehicle_id"] = "car-x"
    path = tmp_path_factory.mktemp("ride") / "r1.csv"
    write_telemetry(path, tel)
    return path


def test_ride_row_recovers_the_hidden_load_and_the_resistance(heater_ride: Path) -> None:
    row = analyse_ride(heater_ride)
    assert row["error"] is None and row["vehicle_id"] == "car-x"
    assert row["top_effect"] == "aux_load" and row["significant"]
    assert abs(row["aux_w"] - 300.0) < 30.0 and row["aux_w_se"] > 0
    assert abs(row["r_i_ohm"] - 0.0247) < 0.03 * 0.0247
    assert abs(row["c_r"] - 0.032) < 0.1 * 0.032
    assert row["content_hash"] == hashlib.sha256(heater_ride.read_bytes()).hexdigest() == content_hash(heater_ride)


def test_unusable_ride_gets_its_reason_not_an_exception(tmp_path: Path) -> None:
    bad = tmp_path / "car" / "bad.csv"
    bad.parent.mkdir()
    bad.write_text("# biro-telemetry: 1\nt_s,speed_mps\n0,1\n")
    row = analyse_ride(bad)
    assert row["error"] and "battery_voltage_v" in row["error"] and row["vehicle_id"] == "car"


def test_rides_table_starts_with_the_contract_columns(heater_ride: Path, tmp_path: Path) -> None:
    table = rides_table([analyse_ride(heater_ride), analyse_ride(tmp_path / "missing.csv")])
    assert table.schema.names[: len(CONTRACT_RIDE_COLUMNS)] == [
        "vehicle_id", "ride_id", "start_utc", "distance_m", "energy_wh", "energy_error_pct", "rmse_power_w",
        "top_effect", "top_effect_params", "significant", "error"]
    errors = table.column("error").to_pylist()
    assert errors[0] is None and "no such file" in errors[1].lower()


def test_find_rides_skips_what_no_reader_claims(tmp_path: Path, heater_ride: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "r.csv").write_bytes(heater_ride.read_bytes())
    (tmp_path / "a" / "truth.json").write_text("{}")
    (tmp_path / "a" / "picture.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    rides, other = find_rides([tmp_path])
    assert rides == [tmp_path / "a" / "r.csv"] and other == [tmp_path / "a" / "picture.png"]


def test_slow_rise_comes_back_as_a_trend_per_30_days() -> None:
    """An ageing pack: R_i rising 1 mΩ a month over 60 daily rides, against its own scatter."""
    from biro_fleet.history import trend_per_30_days

    days = np.arange(60.0)
    x = 0.019 + 0.001 * days / 30.0 + 0.0002 * np.random.default_rng(5).standard_normal(60)
    slope, se = trend_per_30_days(days, x)
    assert abs(slope - 0.001) < 3 * se and se < 0.0002
    assert trend_per_30_days(np.zeros(5), np.ones(5)) is None
