"""The fault table's energy accounting for a restarted dynamics node (bench/fault_table.py
`dynamics_gap`), on synthetic estimate streams whose truth is known by construction (no ROS).

Why: the whole-suite run of 2026-12-24 (load ~2) failed test_kill_nodes' accounting, measured + gaps
74.33 Wh vs the ride's 70.67 Wh: the restarted node's first estimates went out before the observer's
reader had matched its new writer, the observer's first estimate was 4.4 s of ride later, and the gap
taken up to it counted that stretch a second time (the node had counted it already).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from benchload import load_bench

RATE = 3.0  # replay rate: wall s = ride s / RATE
T0 = 1767225600.0  # bus time of the ride's start


@pytest.fixture(scope="module")
def ft():
    return load_bench("fault_table")


def _battery() -> tuple[np.ndarray, np.ndarray]:
    """50 Hz of battery power, 3 kW +- 1.5 kW, with some regeneration around 62 s."""
    t = np.arange(0.0, 100.0 + 1e-9, 0.02)
    p = 3000.0 + 1500.0 * np.sin(t / 5.0) - 4000.0 * np.exp(-((t - 62.0) / 1.5) ** 2)
    return T0 + t, p


def _exact_wh(t: np.ndarray, p: np.ndarray, a: float, b: float) -> float:
    """The truth on a 10x finer grid (independent of the bench's interpolation)."""
    x = np.linspace(a, b, 20001)
    return float(np.trapezoid(np.interp(x, t, p), x)) / 3600.0


def _stream(t, p, pieces: list[tuple[float, float, float, float]]) -> list[tuple[float, float, float, float]]:
    """Estimates at 10 Hz: (stamp, measured J, arrival wall s, measured W). `pieces`: (ride from, ride to,
    counter at `from` in Wh, counting from ride s): the counter is that plus the log's energy since."""
    out = []
    for lo, hi, e0, count_from in pieces:
        for r in np.arange(lo, hi + 1e-9, 0.1):
            e = e0 + _exact_wh(t, p, T0 + count_from, T0 + r) if r > count_from else e0
            out.append((T0 + r, 3600.0 * e, r / RATE, float(np.interp(T0 + r, t, p))))
    return out


def test_first_estimates_unseen_by_the_observer_are_not_counted_twice(ft) -> None:
    t, p = _battery()
    saved_t, kill, counts_from, seen = 50.6, 51.6, 54.2, 58.6  # the failing run's moments
    m0 = _exact_wh(t, p, T0, T0 + saved_t)
    # before the kill it counted from the start; restarted, it resumed m0 and counted again from 54.2 s;
    # the observer received nothing of it before 58.6 s (its reader matched late)
    energy = _stream(t, p, [(0.0, kill - 0.1, 0.0, 0.0)])
    energy += [e for e in _stream(t, p, [(counts_from, 100.0, m0, counts_from)]) if e[0] >= T0 + seen]
    g = ft.dynamics_gap(energy, kill / RATE, {"t_last": T0 + saved_t, "measured_energy_j": 3600.0 * m0}, T0,
                        T0 + kill, t, p)
    truth_gap = _exact_wh(t, p, T0 + saved_t, T0 + counts_from)
    assert g.seen == pytest.approx(T0 + seen)
    assert g.wh == pytest.approx(truth_gap, abs=0.01)
    assert g.end == pytest.approx(T0 + counts_from, abs=0.05)
    assert g.counted_before_kill_wh == pytest.approx(0.0, abs=0.01)
    # the accounting the run checks: the final counter + the gap is the ride's total
    final = energy[-1][1] / 3600.0
    assert final + g.wh == pytest.approx(_exact_wh(t, p, T0, T0 + 100.0), abs=0.02)
    # the old definition (the log's energy up to the first estimate seen) counted 54.2..58.6 s twice
    old = ft.energy_wh(t, p, T0 + saved_t, g.seen)
    twice = _exact_wh(t, p, T0 + counts_from, T0 + seen)
    assert final + old - _exact_wh(t, p, T0, T0 + 100.0) == pytest.approx(twice, abs=0.02) and twice > 1.0


def test_a_node_that_counts_back_to_its_restored_time_is_reported(ft) -> None:
    """A restarted node cannot have counted what was driven before its kill: a counter integrated from
    the restored state's time (through the stretch it never saw) shows as counted_before_kill_wh."""
    t, p = _battery()
    saved_t, kill, seen = 50.6, 51.6, 55.0
    m0 = _exact_wh(t, p, T0, T0 + saved_t)
    energy = _stream(t, p, [(0.0, kill - 0.1, 0.0, 0.0), (seen, 100.0, m0, saved_t)])
    g = ft.dynamics_gap(energy, kill / RATE, {"t_last": T0 + saved_t, "measured_energy_j": 3600.0 * m0}, T0,
                        T0 + kill, t, p)
    made_up = _exact_wh(t, p, T0 + saved_t, T0 + kill - ft.KILL_SLACK_S)
    assert g.counted_before_kill_wh == pytest.approx(made_up, abs=0.01) and made_up > 0.2
    assert g.wh == pytest.approx(0.0, abs=0.01)


def test_a_rejected_state_gaps_from_the_ride_start(ft) -> None:
    """Saved state rejected (None): the counters restart at zero, the gap runs from the ride's start to
    where the new counter begins; estimates without measured power before it count as blind."""
    t, p = _battery()
    kill, counts_from = 30.0, 33.0
    energy = _stream(t, p, [(0.0, kill - 0.1, 0.0, 0.0), (32.0, 100.0, 0.0, counts_from)])
    energy = [(s, e, a, w if s >= T0 + counts_from else math.nan) for s, e, a, w in energy]
    g = ft.dynamics_gap(energy, kill / RATE, None, T0, T0 + kill, t, p)
    assert g.start == T0
    assert g.wh == pytest.approx(_exact_wh(t, p, T0, T0 + counts_from), abs=0.01)
    assert g.blind_s == pytest.approx(1.0, abs=1e-6)
    assert g.counted_before_kill_wh == 0.0


def test_walk_back_finds_where_the_energy_was_reached_through_regeneration(ft) -> None:
    t, p = _battery()
    hi = T0 + 70.0
    for lo_r in (40.0, 58.0, 61.0, 63.0):
        wh = _exact_wh(t, p, T0 + lo_r, hi)
        x = ft._walk_back(t, p, T0 + 20.0, hi, wh)
        assert _exact_wh(t, p, x, hi) == pytest.approx(wh, abs=0.005)
        assert x >= T0 + lo_r - 0.05  # the latest such time


def test_regeneration_right_after_the_kill_is_not_taken_for_a_double_count(ft) -> None:
    """An honest node that starts counting after a stretch of regeneration following its kill has
    counted more than the log's energy from the kill on (that stretch is negative): not reported."""
    t, p = _battery()
    saved_t, kill, counts_from, seen = 59.8, 60.8, 63.0, 66.0  # regeneration around 62 s
    assert _exact_wh(t, p, T0 + kill, T0 + counts_from) < -0.3
    m0 = _exact_wh(t, p, T0, T0 + saved_t)
    energy = _stream(t, p, [(0.0, kill - 0.1, 0.0, 0.0), (seen, 100.0, m0, counts_from)])
    g = ft.dynamics_gap(energy, kill / RATE, {"t_last": T0 + saved_t, "measured_energy_j": 3600.0 * m0}, T0,
                        T0 + kill, t, p)
    assert g.counted_before_seen_wh > _exact_wh(t, p, T0 + kill, T0 + seen) + 0.3
    assert g.counted_before_kill_wh == pytest.approx(0.0, abs=1e-6)
    assert g.wh == pytest.approx(_exact_wh(t, p, T0 + saved_t, T0 + counts_from), abs=0.01)
