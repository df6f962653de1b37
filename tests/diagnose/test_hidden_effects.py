"""Each hidden effect of the virtual car comes out as the top significant candidate, with its value.

These rides come from `biro simulate`'s virtual car (the same `Model`, through the driver and the
sensor-noise model): they test the whole path on realistic signals, but cannot see a wrong factor
or sign that the Model shares with itself. test_reference_rides.py makes its rides from the contract
written again (tests/reference_physics.py) and gives each significance gate a ride of its own."""

import numpy as np
import pytest

from biro_core.commands.diagnose import diagnose_file


def top(diag):
    sig = [c for c in diag.candidates if c.significant]
    return sig[0] if sig else None


@pytest.mark.parametrize(
    ("cycle", "effect", "truth"),
    [
        ("paper-route", "aux_load:power_w=150", {"power_w": 150.0}),
        ("paper-route", "wind:speed_mps=4,from_deg=60", {"speed_mps": 4.0}),
        ("hilly", "extra_mass:mass_kg=90", {"mass_kg": 90.0}),
        ("ece15", "extra_mass:mass_kg=120", {"mass_kg": 120.0}),
    ],
)
def test_hidden_effect_is_found_fitted_and_added(ride_factory, cycle, effect, truth):
    path = ride_factory(cycle, [effect], seed=11)
    name = effect.split(":")[0]
    diag, _ = diagnose_file(path)
    best = top(diag)
    assert best is not None and best.effect == name, [(c.effect, c.significant, c.reason) for c in diag.candidates]
    for key, value in truth.items():
        assert best.params[key] == pytest.approx(value, rel=0.25)
    after, _ = diagnose_file(path, adds=[name])
    assert after.rmse_power_w <= 0.5 * diag.rmse_power_w
    assert abs(after.energy_error_pct) <= 2.0
    assert not any(c.significant for c in after.candidates if c.effect == name)


@pytest.mark.parametrize(
    ("cycle", "drop", "truth"),
    [
        ("paper-route", "motor_losses", {"c1_w_s_per_rad": 10.0, "c2_w_per_nm2": 0.0311}),
        ("hilly", "grade", {}),
        ("paper-route", "regen", {}),
    ],
)
def test_dropped_base_effect_is_found(ride_factory, cycle, drop, truth):
    path = ride_factory(cycle, seed=5)
    diag, _ = diagnose_file(path, drops=[drop])
    best = top(diag)
    assert best is not None and best.effect == drop, [(c.effect, c.significant) for c in diag.candidates]
    for key, value in truth.items():
        assert best.params[key] == pytest.approx(value, rel=0.25)
    assert best.rmse_power_w_after <= 0.5 * diag.rmse_power_w
    assert abs(best.energy_error_pct_after) <= 2.0


def test_added_effect_with_given_values_is_used_as_given(ride_factory):
    path = ride_factory("paper-route", ["aux_load:power_w=150"], seed=2)
    diag, _ = diagnose_file(path, adds=["aux_load:power_w=150"])
    assert diag.added[0].params["power_w"] == 150.0 and not diag.added[0].fitted
    assert diag.added[0].rmse_after < 0.5 * diag.added[0].rmse_before
    assert abs(diag.energy_error_pct) < 1.0


def test_wind_direction_is_recovered_on_an_out_and_back_ride(ride_factory):
    path = ride_factory("paper-route", ["wind:speed_mps=5,from_deg=240"], seed=8)
    diag, _ = diagnose_file(path)
    best = top(diag)
    assert best.effect == "wind"
    diff = (best.params["from_deg"] - 240.0 + 180.0) % 360.0 - 180.0
    assert abs(diff) < 30.0


def test_clean_rides_have_no_significant_candidate(ride_factory):
    """≥ 20 rides with no missing effect (routes, seeds, noise, crew, temperature): ≤ 5 % false positives."""
    rides = []
    for seed in range(7):
        rides.append(("paper-route", dict(seed=seed, noise=seed % 3 != 2, crew_mass_kg=80.0 + 40 * (seed % 3))))
    for seed in range(6):
        rides.append(("hilly", dict(seed=seed, noise=True, ambient_temp_c=5.0 + 3 * seed)))
    for seed in range(5):
        rides.append(("ece15", dict(seed=seed, noise=seed != 0, soc0_pct=60.0 + 5 * seed)))
    for seed in range(2):
        rides.append(("wltc1", dict(seed=seed, noise=True)))
    false_pos = []
    for cycle, kw in rides:
        diag, _ = diagnose_file(ride_factory(cycle, **kw))
        sig = [c.effect for c in diag.candidates if c.significant]
        if sig:
            false_pos.append((cycle, kw, sig))
        assert abs(diag.energy_error_pct) < 2.0
    assert len(rides) >= 20
    assert len(false_pos) <= 0.05 * len(rides), false_pos


def test_too_short_or_flat_ride_says_so(ride_factory, tmp_path):
    path = ride_factory("ece15", ["aux_load:power_w=300"], seed=1)
    text = path.read_text().splitlines()
    header = next(i for i, line in enumerate(text) if not line.startswith("#"))
    short = tmp_path / "short.csv"
    short.write_text("\n".join(text[: header + 1 + 300]))  # 30 s
    diag, _ = diagnose_file(short)
    assert any("too short" in n for n in diag.notes)
    assert not any(c.significant for c in diag.candidates)
    flat, _ = diagnose_file(path, drops=["grade"])
    grade = next(c for c in flat.candidates if c.effect == "grade")
    assert not grade.judged and "grade cannot be judged" in grade.reason


def test_missing_columns_name_what_cannot_be_judged(ride_factory, tmp_path):
    path = ride_factory("paper-route", seed=3)
    lines = path.read_text().splitlines()
    header_i = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    cols = lines[header_i].split(",")
    keep = [i for i, c in enumerate(cols) if c in ("t_s", "speed_mps", "battery_voltage_v", "battery_current_a")]
    slim = tmp_path / "slim.csv"
    slim.write_text("\n".join(lines[:header_i] + [",".join(lines[k].split(",")[i] for i in keep)
                                                  for k in range(header_i, len(lines))]))
    diag, _ = diagnose_file(slim)
    text = " ".join(diag.notes)
    assert "grade cannot be judged" in text and "cold_road_load cannot be judged" in text and "headwind" in text
    by = {c.effect: c for c in diag.candidates}
    assert not by["cold_road_load"].judged
    assert np.isfinite(diag.rmse_power_w)
