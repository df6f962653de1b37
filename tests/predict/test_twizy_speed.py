"""The speed model on real Renault Twizy trips (the shared data's only rides with speed limits): a route's speed
limits reach the model and make its held-out segment speeds better.

Each held-out trip's segment speeds are predicted from its route file alone (written and read back by the
project's route reader), by a KNN trained on the other 16 trips, and scored against the speeds the trip was
driven at: the paper's linear correlation (LC) and relative error (RE = Σ(a − v)² / Σ(a − ā)²). The same with
the speed-limit column removed from every route is what the model knows without limits. Skips, naming
BIRO_REAL_DATA, without the shared data. A slice of bench/study_predict.py --twizy-speed (~2 s of its ~2 min).
"""

from __future__ import annotations

import numpy as np
import pytest
from benchload import load_bench

from biro_core.predict.speed import FEATURES, SpeedModel

pytestmark = pytest.mark.realdata
# four trips, three drivers' routes, two with 20 km/h zones (T1_07_01, T2_03_30)
HELD_OUT = ("T1_07_01_2021", "T2_03_30_2021", "T3_05_25_2021_04", "T3_06_07_2021")


def load_study():
    return load_bench("study_predict")


def test_speed_limits_in_the_route_improve_the_held_out_segment_speeds(real_data) -> None:
    folder = real_data("renault_twizy")  # skips first, naming BIRO_REAL_DATA, without the data
    study = load_study()
    trips = study.twizy_trips(folder)
    assert len(trips) == 17
    held = [i for i, t in enumerate(trips) if t.name in HELD_OUT]
    assert len(held) == len(HELD_OUT)
    # the route file carries the limits (held along the distance) and the segments see them: the logged limits
    # of these trips are 20-80 km/h
    limit = trips[held[0]].seg[True].features[:, FEATURES.index("speed_limit_mps")]
    assert set(np.round(limit * 3.6)) <= {20.0, 40.0, 60.0, 80.0} and np.ptp(limit) > 0
    assert np.all(trips[held[0]].seg[False].features[:, FEATURES.index("speed_limit_mps")] == 0)
    # the model trained with limits uses them; without, it has nothing to use
    y = np.concatenate([t.speed for t in trips[1:]])
    used = {k: SpeedModel("knn").fit(np.vstack([t.seg[k].features for t in trips[1:]]), y).columns
            for k in (True, False)}
    assert FEATURES.index("speed_limit_mps") in used[True]
    assert not {FEATURES.index("speed_limit_mps"), FEATURES.index("has_limit")} & set(used[False])
    scores = {}
    for limits in (True, False):
        r = study.twizy_held_out(trips, "knn", limits, held)
        v, a = np.concatenate(r["v"]), np.concatenate(r["a"])
        lc, re, _mare = study.paper_metrics(v, a)
        # independent check of the metric: RE from its definition on the same segments
        ok = a > 0.5
        assert re == pytest.approx(np.sum((a[ok] - v[ok]) ** 2) / np.sum((a[ok] - a[ok].mean()) ** 2))
        scores[limits] = (lc, re)
    print(f"held-out {', '.join(HELD_OUT)}: with limits LC {scores[True][0]:.3f} RE {scores[True][1]:.3f}, "
          f"without LC {scores[False][0]:.3f} RE {scores[False][1]:.3f}")
    (lc_with, re_with), (lc_without, re_without) = scores[True], scores[False]
    # both, by a margin (measured on these four trips: LC 0.69 against 0.45, RE 0.66 against 1.15)
    assert lc_with > lc_without + 0.1 and re_with < re_without - 0.1
