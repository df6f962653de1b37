"""`biro fleet` end to end on the shared synthetic fleet (tests/fleet/conftest.py): detection, tables,
report, and the re-run that computes only the 5 rides added since the first run."""

from __future__ import annotations

import json

import pyarrow.parquet as pq

from biro_fleet.demo import EXPECTED_EFFECT, read_truth
from biro_fleet.tables import CONTRACT_RIDE_COLUMNS


def test_rerun_after_adding_5_rides_computes_only_those(analysed_fleet) -> None:
    first, second = analysed_fleet.first.stats, analysed_fleet.second.stats
    n, held = analysed_fleet.cars * analysed_fleet.rides, len(analysed_fleet.held_back)
    assert held == 5
    assert first.rides == n - held and first.computed == first.rides and first.cached == 0
    assert second.rides == n
    assert (second.computed, second.cached) == (held, n - held)
    assert f"{held} computed, {n - held} skipped" in second.line()
    computed_now = {r["path"] for r in analysed_fleet.second.rows} - {r["path"] for r in analysed_fleet.first.rows}
    assert computed_now == {str(p) for p in analysed_fleet.held_back}


def test_every_planted_fault_found_on_its_car_within_2_rides_and_named(analysed_fleet) -> None:
    truth = read_truth(analysed_fleet.rides_dir)
    flags = {c.vehicle_id: c.flags for c in analysed_fleet.second.cars}
    assert {f["fault"] for f in truth["faults"].values()} == set(EXPECTED_EFFECT)  # every kind planted
    for car, planted in truth["faults"].items():
        near = [f for f in flags[car] if abs(f.ride_index - planted["from_ride_index"]) <= 2]
        assert near, f"{car}: planted {planted['fault']} from ride {planted['from_ride_index']}, flags {flags[car]}"
        assert near[0].effect == EXPECTED_EFFECT[planted["fault"]], (car, near[0].describe())
    false = [c for c in truth["clean"] if flags[c]]
    assert len(false) <= 1, false
    scored = analysed_fleet.second.scored
    assert len(scored["found"]) == len(truth["faults"]) and not scored["missed"]


def test_planted_sizes_come_back(analysed_fleet) -> None:
    """The flag's size against what was planted (demo.py): 400 W heater, +20 % C_r, +30 % R_i, 60 kg."""
    truth = read_truth(analysed_fleet.rides_dir)
    cars = {c.vehicle_id: c for c in analysed_fleet.second.cars}
    for car, planted in truth["faults"].items():
        f = max(cars[car].flags, key=lambda f: abs(f.z))
        if planted["fault"] == "heater":
            assert 340 < f.change < 460
        elif planted["fault"] == "rolling":
            assert 12 < f.change_pct < 28
        elif planted["fault"] == "battery":
            assert 25 < f.change_pct < 35
        else:
            assert 40 < f.effect_params["mass_kg"] < 80


def test_rides_table_has_the_contract_columns_and_one_row_per_ride(analysed_fleet) -> None:
    out = analysed_fleet.second.out_dir
    rides = pq.read_table(out / "rides.parquet")
    assert rides.schema.names[: len(CONTRACT_RIDE_COLUMNS)] == CONTRACT_RIDE_COLUMNS
    assert rides.num_rows == analysed_fleet.cars * analysed_fleet.rides
    ids = rides.column("ride_id").to_pylist()
    assert len(set(ids)) == len(ids)
    assert all(e is None for e in rides.column("error").to_pylist())
    assert all(s.year == 2026 for s in rides.column("start_utc").to_pylist())
    for row in rides.to_pylist():
        if row["top_effect"]:
            assert isinstance(json.loads(row["top_effect_params"]), dict)
    # the table says which cars carry the fault: the rides of the heater car after its start name aux_load
    truth = read_truth(analysed_fleet.rides_dir)
    heater = next(c for c, f in truth["faults"].items() if f["fault"] == "heater")
    after = [r for r in rides.to_pylist() if r["vehicle_id"] == heater
             and r["ride_id"] >= truth["faults"][heater]["from_ride_id"]]
    assert after and all(r["top_effect"] == "aux_load" and r["significant"] for r in after)


def test_vehicles_table_says_which_cars_are_flagged(analysed_fleet) -> None:
    truth = read_truth(analysed_fleet.rides_dir)
    vehicles = pq.read_table(analysed_fleet.second.out_dir / "vehicles.parquet").to_pylist()
    assert len(vehicles) == analysed_fleet.cars
    by = {v["vehicle_id"]: v for v in vehicles}
    for car, planted in truth["faults"].items():
        assert by[car]["flagged"] and EXPECTED_EFFECT[planted["fault"]] in by[car]["effects_found"]
        assert by[car]["rides"] == analysed_fleet.rides and by[car]["joint_rides"] >= 3
    ranks = sorted(vehicles, key=lambda v: v["rank"])
    assert {v["vehicle_id"] for v in ranks[: len(truth["faults"])]} == set(truth["faults"])  # faulty cars first
    heater = next(c for c, f in truth["faults"].items() if f["fault"] == "heater")
    assert 340 < by[heater]["joint_aux_load.power_w"] < 460  # the joint fit over the car's current rides


def test_report_says_so(analysed_fleet) -> None:
    html = (analysed_fleet.second.out_dir / "report.html").read_text()
    n = len(read_truth(analysed_fleet.rides_dir)["faults"])
    assert f"{n} of {n} planted faults found on their car" in html
    for section in ("ranking-table", "effects-table", "joint-table", "trends"):
        assert f"id='{section}'" in html
    assert html.count("<img ") == 1 and "data:image/png;base64," in html
