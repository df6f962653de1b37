"""The predictor on real BMW i3 trips (TUM): winter trips held out, the other winter trips as history.

Skips, naming BIRO_REAL_DATA, without the shared data. The full leave-one-trip-out over all 27 trips, with
the issue's baselines, is bench/study_predict.py (~2-6 min); this is a ~1.5 min slice of it.
"""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.importers import import_ride
from biro_core.model import Model
from biro_core.predict import Predictor, checkpoints, history_ride
from biro_core.profile import load_profile
from biro_core.routefile import route_from_ride

pytestmark = pytest.mark.realdata
WINTER = ["TripB02", "TripB03", "TripB05", "TripB06", "TripB11", "TripB17", "TripB18", "TripB19", "TripB20"]
HELD_OUT = "TripB16"
ALL_WINTER = [*WINTER, HELD_OUT, "TripB13"]
EARLY = (0.10, 0.25, 0.50)


def test_a_held_out_winter_trip_is_predicted_and_refined(real_data) -> None:
    folder = real_data("bmw_i3_tum")
    model = Model(load_profile("bmw_i3"))
    tels = {t: import_ride(folder / f"{t}.csv.gz", "tum-bmw-i3").telemetry for t in [*WINTER, HELD_OUT]}
    predictor = Predictor(model).fit([history_ride(tels[t], model) for t in WINTER])
    test = tels[HELD_OUT]
    plan = predictor.plan(route_from_ride(test))
    ests, measured = checkpoints(predictor, plan, test)
    # the measured energy is the logged V·I
    c = test.columns
    vi = np.trapezoid(c["battery_voltage_v"] * c["battery_current_a"], c["t_s"])
    assert measured == pytest.approx(vi, rel=1e-3)
    before = plan.before
    errors = [(e.energy_j - measured) / measured for e in ests]
    print(f"{HELD_OUT}: before {(before.energy_j - measured) / measured * 100:+.1f} % "
          f"[{before.p05_j / measured:.2f}, {before.p95_j / measured:.2f}], online "
          + ", ".join(f"{e.fraction:.0%} {err * 100:+.1f} %" for e, err in zip(ests, errors, strict=True)))
    # the winter trips' energy per km varies by ~±15 %: before the ride within 20 %, at 90 % within 5 %
    assert abs(before.energy_j - measured) / measured < 0.20
    assert abs(errors[-1]) < 0.05
    # the interval narrows as the ride goes on, and the last one still holds the measurement
    assert ests[-1].p95_j - ests[-1].p05_j < 0.5 * (before.p95_j - before.p05_j)
    assert ests[-1].p05_j <= measured <= ests[-1].p95_j
    # range: the i3's pack at the trip's start SOC over the predicted consumption, a winter figure (60-200 km)
    assert 60.0 < before.range_km < 200.0


def test_early_checkpoints_on_held_out_winter_trips(real_data) -> None:
    """Each of the 11 winter trips held out, the other 10 as history: the energy used so far counts in full and
    the aux / road-load states only beyond 3 prior spreads (online.effective_states). Measured on this slice:
    mean |error| over the trips and the 10 / 25 / 50 % checkpoints 7.1 %, with the share-driven blend and every
    state extrapolated (before e4b97a5) 9.6 %; the intervals hold 9-11 of the 11 trips at each checkpoint."""
    folder = real_data("bmw_i3_tum")
    model = Model(load_profile("bmw_i3"))
    tels = {t: import_ride(folder / f"{t}.csv.gz", "tum-bmw-i3").telemetry for t in ALL_WINTER}
    hist = {t: history_ride(tel, model) for t, tel in tels.items()}
    errors, inside = [], np.zeros(len(EARLY), dtype=int)
    for name, tel in tels.items():
        predictor = Predictor(model).fit([h for t, h in hist.items() if t != name])
        ests, measured = checkpoints(predictor, predictor.plan(route_from_ride(tel)), tel, EARLY)
        assert [e.fraction for e in ests] == list(EARLY)
        errors.append([abs(e.energy_j - measured) / measured for e in ests])
        inside += [e.p05_j <= measured <= e.p95_j for e in ests]
    err = np.array(errors)
    print("winter slice, mean |error| at 10/25/50 %:", np.round(err.mean(axis=0) * 100, 1), "inside:", inside)
    assert err.mean() < 0.08
    assert np.all(inside >= 9), inside
