"""biro_core.predict.live.LiveFeed (the predictor node's core): fed sample by sample it gives exactly the
estimates of `online.refine` (the path of `biro predict --ride`) on the same samples, and its saved state
is restored only when sane and made for this route, profile and history.

Independent truth: `refine` forms its windows in one batch (numpy bincount of trapezoid weights); the
feed forms them incrementally. Virtual rides (tests/predict/virtual.py): a known heater from 400 s on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "predict"))
from virtual import model, route_of, virtual_ride  # noqa: E402

from biro_core.numerics import cumulative_trapezoid  # noqa: E402
from biro_core.predict import Predictor, history_ride  # noqa: E402
from biro_core.predict.live import LiveFeed  # noqa: E402
from biro_core.predict.online import physics_power, refine  # noqa: E402
from biro_core.ride import prepare_ride  # noqa: E402

LENGTH_M = 3000.0


@pytest.fixture(scope="module")
def trained():
    m = model()
    rides = [history_ride(virtual_ride(s, length_m=LENGTH_M, temp_c=5.0 + 3 * s), m) for s in range(4)]
    p = Predictor(m).fit(rides)
    return p, p.plan(route_of(LENGTH_M, stop_every_m=700.0))


@pytest.fixture(scope="module")
def ride():
    return virtual_ride(40, length_m=LENGTH_M, heater_w=2500.0, heater_from_s=120.0)


def _feed(feed: LiveFeed, part, upto: int | None = None, start: int = 0) -> None:
    """The samples of a prepared ride into the feed, with the offline residual (the dynamics node's role)."""
    mp, rp = physics_power(feed.predictor.model, part.inputs)
    used = cumulative_trapezoid(part.measured_power, part.inputs.t_s)
    for i in range(start, len(part.inputs) if upto is None else upto):
        assert feed.push(float(part.inputs.t_s[i]), float(part.measured_power[i] - mp[i]), float(rp[i]),
                         float(part.distance[i]), float(used[i]))


def _same(a, b) -> None:
    for name in ("energy_j", "p05_j", "p95_j", "fraction"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9, abs=1e-9), name
    assert (a.range_km is None) == (b.range_km is None)


@pytest.mark.parametrize("cut_s", [40.0, 127.3, 301.0])
def test_sample_by_sample_gives_the_batch_estimate(trained, ride, cut_s):
    predictor, plan = trained
    t = ride.column("t_s")
    part = prepare_ride(ride.select(t <= cut_s), predictor.model.profile)
    feed = LiveFeed(predictor, plan)
    _feed(feed, part)
    assert feed.refiner.updates >= int(cut_s // 15) - 1
    _same(feed.estimate(), refine(predictor, plan, part))


def test_state_restored_when_sane_and_refused_otherwise(trained, ride, tmp_path):
    predictor, plan = trained
    part = prepare_ride(ride, predictor.model.profile)
    n = len(part.inputs)
    whole = LiveFeed(predictor, plan, fingerprint="abc")
    _feed(whole, part)
    first = LiveFeed(predictor, plan, fingerprint="abc")
    _feed(first, part, upto=n // 2)
    path = tmp_path / "state.json"
    first.save(path)
    t_next = float(part.inputs.t_s[n // 2])
    resumed = LiveFeed(predictor, plan, fingerprint="abc")
    assert resumed.restore(path, now_s=t_next).startswith("resumed")
    _feed(resumed, part, start=n // 2)
    _same(resumed.estimate(), whole.estimate())  # a restart mid-ride loses nothing

    def refused(edit, now_s=t_next, fp="abc") -> str:
        data = json.loads(path.read_text())
        edit(data)
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        feed = LiveFeed(predictor, plan, fingerprint=fp)
        msg = feed.restore(bad, now_s=now_s)
        assert feed.prev is None and feed.refiner.updates == 0, msg  # nothing of it was taken
        return msg

    def nan_cov(d):
        d["P"][0][0] = float("nan")

    def neg_cov(d):
        d["P"][1][1] = -1.0

    def wild(d):
        d["x"][1] = 50.0

    assert "not finite" in refused(nan_cov)
    assert "positive definite" in refused(neg_cov)
    assert "bounds" in refused(wild)
    assert "another route" in refused(lambda d: None, fp="other")
    assert "old" in refused(lambda d: None, now_s=t_next + 3600.0)
    assert "after the first sample" in refused(lambda d: None, now_s=t_next - 100.0)
    (tmp_path / "a_file").write_text("")
    assert "cannot save state" in first.try_save(tmp_path / "a_file" / "state.json")  # its folder is a file
    assert first.try_save(tmp_path / "new" / "state.json") is None and (tmp_path / "new" / "state.json").is_file()
    (tmp_path / "junk.json").write_text("{not json")
    assert "unreadable" in LiveFeed(predictor, plan).restore(tmp_path / "junk.json")


def test_bad_samples_are_refused_and_cost_nothing(trained, ride):
    predictor, plan = trained
    part = prepare_ride(ride.select(ride.column("t_s") <= 100.0), predictor.model.profile)
    clean, dirty = LiveFeed(predictor, plan), LiveFeed(predictor, plan)
    _feed(clean, part)
    mp, rp = physics_power(predictor.model, part.inputs)
    used = cumulative_trapezoid(part.measured_power, part.inputs.t_s)
    for i in range(len(part.inputs)):
        args = (float(part.inputs.t_s[i]), float(part.measured_power[i] - mp[i]), float(rp[i]),
                float(part.distance[i]), float(used[i]))
        dirty.push(*args)
        if i % 7 == 3:
            assert not dirty.push(*args)  # a repeated stamp
            assert not dirty.push(args[0] + 0.01, float("nan"), *args[2:])
    assert dirty.rejected == 2 * len(range(3, len(part.inputs), 7))
    _same(dirty.estimate(), clean.estimate())
    assert np.isfinite(clean.estimate().energy_j)
