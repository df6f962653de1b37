"""Advice on a route file (contract §8): the reference stops at the stop lines, keeps the limits and the
length; the advice brakes for a stop ahead, goes after a wait, and falls back to the last plan."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.model import Model
from biro_core.mpc.advisor import STOP_DWELL_S, Advisor, route_cycle
from biro_core.mpc.plan import SolveFailure
from biro_core.routefile import parse_route


@pytest.fixture(scope="module")
def route(route_text):
    return parse_route(route_text, "test-route.csv")


def test_the_reference_keeps_length_limits_and_stops(route):
    cyc = route_cycle(route, top_speed_mps=12.5)
    assert np.trapezoid(cyc.speed_mps, cyc.t_s) == pytest.approx(600.0, abs=1.0)
    assert cyc.speed_mps.max() <= 8.33 + 1e-6
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (cyc.speed_mps[1:] + cyc.speed_mps[:-1]) * np.diff(cyc.t_s))])
    beyond = dist > 452.0  # past the 6 m/s limit's knot (interpolated between 300 and 450 m)
    assert cyc.speed_mps[beyond].max() <= 6.0 + 1e-6
    standing = (cyc.speed_mps == 0.0) & (np.abs(dist - 300.0) < 1.0)
    assert standing.sum() * 0.1 >= STOP_DWELL_S - 0.2  # it stands at the stop line
    assert cyc.route is not None and cyc.route.slope_at(np.array([75.0]))[0] > 0.0  # uphill to 150 m


def test_advice_brakes_for_the_stop_ahead_and_goes_after_a_wait(route):
    adv = Advisor(Model("biro"), route, budget_s=5.0)
    before = adv.advise(8.0, 270.0, 0.8)
    assert before.advised_accel_mps2 < 0.0 and before.horizon_speed_mps[-1] == pytest.approx(0.0, abs=0.05)
    waiting = adv.advise(0.0, 300.0, 0.8)  # stood at the line longer than the reference's dwell
    assert waiting.advised_speed_mps > 0.0
    cruising = adv.advise(7.0, 100.0, 0.8)  # below the band (8.33 m/s − 3 km/h): it regains it and keeps it
    assert cruising.advised_accel_mps2 > 0.0
    later = cruising.horizon_speed_mps[20:]
    assert np.all(np.abs(later - 8.33) <= 3.0 / 3.6 + 1e-6)
    assert not cruising.fallback and cruising.solve_ms > 0.0


def test_a_failed_solve_gives_the_last_plan_shifted(route, monkeypatch):
    adv = Advisor(Model("biro"), route, budget_s=5.0)
    first = adv.advise(5.0, 100.0, 0.8, now_s=10.0)

    def broken(*args):
        raise SolveFailure("forced")

    monkeypatch.setattr(adv.ctl, "solve", broken)
    later = adv.advise(5.2, 101.0, 0.8, now_s=10.4)
    assert later.fallback and later.reason == "forced" and adv.stats.failures == 1
    assert later.advised_speed_mps == pytest.approx(first.horizon_speed_mps[3])  # two steps on


def test_the_envelope_search_plans_as_the_halving_does(route):
    # the node's multiplier search from a warm start (the plans' lower envelope, eco.plan_speeds) against the
    # halving it replaced, on the same states: the same advice, the distance kept at least as closely
    from dataclasses import replace

    half, env = Advisor(Model("biro"), route, budget_s=5.0), Advisor(Model("biro"), route, budget_s=5.0)
    half.ctl.settings = replace(half.ctl.settings, search="bisect")
    assert env.ctl.settings.search == "envelope"
    far = []
    for k in range(60):  # 12 s of a car a little behind the reference, advised 5 times a second
        d, v, t = 40.0 + 1.6 * k, 7.6 + 0.3 * np.sin(0.3 * k), 0.2 * k
        errs = []
        for adv in (half, env):
            a = adv.advise(v, d, 0.8, now_s=t)
            hs, t0 = a.horizon_speed_mps, adv.reference_time(d)
            target = float(adv.ref.distance(t0 + adv.dt * (hs.size - 1))) - d
            errs.append((a.advised_speed_mps, abs(float(np.sum(0.5 * adv.dt * (hs[1:] + hs[:-1]))) - target)))
        far.append(abs(errs[0][0] - errs[1][0]))
        assert errs[1][1] <= errs[0][1] + 0.02
    assert np.median(far) < 1e-6 and max(far) < 0.1
