"""The diagnosis workflow on the real BMW i3 trips (issue 4, item 5): summer calibration, winter diagnosis,
the missing effect named and added, heating hidden and found, accuracy on trips not used for calibration.

Independent truth: the battery energy the car measured (V·I), the heating + A/C power it logged (hidden
from the diagnosis in the --no-aux case), Argonne's coast-down as the starting road load.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from i3_trips import FREE_SUMMER, SUMMER, WINTER

from biro_core.cli import main
from biro_core.diagnose import terminal_power
from biro_core.fit import energy_error_pct, fit_profile, parse_free
from biro_core.model import Model
from biro_core.profile import load_profile
from biro_core.ride import load_ride, prepare_ride

pytestmark = pytest.mark.realdata


def _csv(folder: Path, trips: list[str], suffix: str = "") -> list[str]:
    return [str(folder / f"{t}{suffix}.csv") for t in trips]


def _free(specs: list[str]) -> list[str]:
    return [a for s in specs for a in ("--free", s)]


@pytest.fixture(scope="module")
def summer_profile(i3_trips, start_profile, tmp_path_factory) -> Path:
    """`biro fit` on the summer trips A01–A16 (logged heating + A/C given) from Argonne's coast-down."""
    out = tmp_path_factory.mktemp("summer") / "summer.yaml"
    rc = main(["fit", *_csv(i3_trips, SUMMER), "--profile", str(start_profile), *_free(FREE_SUMMER), "--out", str(out)])
    assert rc == 0 and out.exists()
    return out


def test_winter_error_named_effect_and_error_after(i3_trips, summer_profile, tmp_path):
    prof = load_profile(str(summer_profile))
    # the calibrated values are physical: no parameter pinned at a bound that means "no loss"
    dm = prof.effects["drive_map"]
    assert 0.0 < dm["k_power"] < 0.2 and 100.0 < dm["idle_power_w"] < 1500.0
    # step 1: the summer profile under-predicts every long winter trip (`biro diagnose`, per trip)
    errors, tops = {}, {}
    for trip in WINTER:
        js = tmp_path / f"{trip}.json"
        argv = ["diagnose", str(i3_trips / f"{trip}.csv"), "--profile", str(summer_profile), "--json", str(js)]
        assert main(argv) == 0
        d = json.loads(js.read_text())
        errors[trip] = d["fit"]["energy_error_pct"]
        sig = [c for c in d["candidates"] if c["significant"]]
        tops[trip] = sig[0]["effect"] if sig else None
    med = float(np.median(list(errors.values())))
    assert -25.0 < med < -8.0, errors  # the issue's simple study: −16 %
    assert sum(e < 0 for e in errors.values()) >= 9, errors
    # per trip, the diagnosis names an effect that adds winter energy on most trips
    assert sum(t in ("cold_road_load", "aux_load") for t in tops.values()) >= 7, tops
    # step 2: jointly over the winter trips (one value for all), cold_road_load is named first
    js = tmp_path / "joint.json"
    assert main(["fit", *_csv(i3_trips, WINTER), "--profile", str(summer_profile), "--rank", "--json", str(js)]) == 0
    joint = json.loads(js.read_text())["candidates"]
    assert joint[0]["effect"] == "cold_road_load" and joint[0]["significant"], joint
    assert all(c["effect"] != "wind" for c in joint)  # no heading in the TUM logs: wind cannot be judged jointly
    k = joint[0]["params"]["per_kelvin"]
    assert 0.005 < k < 0.04  # physical: +7–60 % road load at 5 °C
    # step 3: adding it (`biro fit … --add cold_road_load`), the winter error falls within ±5 % median
    winter = tmp_path / "winter.yaml"
    assert main(["fit", *_csv(i3_trips, WINTER), "--profile", str(summer_profile), "--add", "cold_road_load",
                 "--free", "cold_road_load", "--out", str(winter)]) == 0
    m_w = Model(load_profile(str(winter)))
    rides = [prepare_ride(load_ride(i3_trips / f"{t}.csv"), prof) for t in WINTER]
    after = [energy_error_pct(r, terminal_power(m_w, r.inputs)) for r in rides]
    assert abs(float(np.median(after))) <= 5.0, after
    assert float(np.median(np.abs(after))) < 0.5 * float(np.median(np.abs(list(errors.values()))))


def test_heating_hidden_aux_load_is_found_with_the_logged_power(i3_trips, tmp_path):
    """Winter trips with heating hidden (--no-aux), the bundled profile: aux_load is the top significant
    candidate and its power is within max(30 %, 350 W) of the logged mean heating + A/C."""
    found, close, rows = 0, 0, []
    for trip in WINTER:
        js = tmp_path / f"{trip}.json"
        assert main(["diagnose", str(i3_trips / f"{trip}_noaux.csv"), "--json", str(js)]) == 0
        d = json.loads(js.read_text())
        assert d["model"]["profile"] == "bmw_i3"
        tel = load_ride(i3_trips / f"{trip}.csv")
        t = tel.column("t_s")
        logged = float(np.trapezoid(np.nan_to_num(tel.column("aux_power_w")), t) / (t[-1] - t[0]))
        sig = [c for c in d["candidates"] if c["significant"]]
        aux = next(c for c in d["candidates"] if c["effect"] == "aux_load")
        err = aux["params"]["power_w"] - logged
        top = bool(sig) and sig[0]["effect"] == "aux_load"
        found += top
        close += top and abs(err) <= max(0.3 * logged, 350.0)
        rows.append((trip, sig[0]["effect"] if sig else None, round(logged), round(aux["params"]["power_w"])))
    # the goal: every trip; a simple calibrated model with a cold road-load term: about two in three
    assert found >= 9 and close >= 9, rows


@pytest.fixture(scope="module")
def heldout_errors(i3_trips, start_profile) -> dict[str, float]:
    """Three folds over all 27 trips (each mixes summer and winter): the bundled model structure, calibrated
    from Argonne's start on the other two folds, predicts the held-out trips (aux given, nothing added)."""
    start = load_profile(str(start_profile))
    trips = SUMMER + WINTER
    rides = {t: prepare_ride(load_ride(i3_trips / f"{t}.csv"), start) for t in trips}
    # battery_resistance_temp moves only the voltage and SOC, not the terminal power these errors compare
    model = Model(start).with_effect("cold_road_load").with_effect("battery_resistance_temp")
    assert model.names == load_profile("bmw_i3").model  # the structure the bundled profile ships
    free = parse_free(model, FREE_SUMMER + ["cold_road_load"])
    errs = {}
    for k in range(3):
        test = trips[k::3]
        fitted = fit_profile(model, [(t, rides[t]) for t in trips if t not in test], free).model
        for t in test:
            errs[t] = energy_error_pct(rides[t], terminal_power(fitted, rides[t].inputs))
    return errs


def test_energy_error_on_trips_not_used_for_calibration(heldout_errors):
    a = np.abs(np.array(list(heldout_errors.values())))
    b = np.abs([e for t, e in heldout_errors.items() if t.startswith("TripB")])
    print(f"\nthree folds: median |error| {np.median(a):.1f} %, p90 {np.percentile(a, 90):.1f} %, "
          f"winter median {np.median(b):.1f} %")  # quoted in docs/real-data.md §6
    # NREL FASTSim 3.1 given the same logged HVAC power: median 6.9–7.9 %, p90 15 %. Ours beats its median;
    # its p90 is set by trips whose logged auxiliaries are known to be wrong (docs/real-data.md)
    assert np.median(a) < 6.9, heldout_errors
    assert np.percentile(a, 90) < 20.0, heldout_errors
    # the winter trips (heating logged on LIN, the reliable channel) are predicted well
    assert np.median(b) < 5.0, heldout_errors


@pytest.mark.xfail(strict=True, reason="goal not reached: p90 18 % on held-out trips (docs/real-data.md)")
def test_energy_error_goal_of_the_issue(heldout_errors):
    """The issue's goal: well under a simple calibrated model with a cold road-load term (3.5 %, 9.4 %)."""
    a = np.abs(np.array(list(heldout_errors.values())))
    assert np.median(a) < 3.5 and np.percentile(a, 90) < 9.4
