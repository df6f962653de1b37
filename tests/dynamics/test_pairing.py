"""Stamp pairing and clock jumps of the dynamics node (biro_dynamics.pairing, no rclpy needed).

Truth: the pairing rule itself (the latest message of each input stamped at or before the motor
sample, within its timeout; a sample waits for its battery data at most `wait_s`), on hand-made
stamps whose right partner is known by construction.
"""

from __future__ import annotations

import math
import random
from types import SimpleNamespace as NS

import pytest

from biro_dynamics.pairing import PAIRING_TOLERANCE_S, StampPairing, sample_at

TIMEOUTS = {"battery": 0.5, "elevation": 2.0, "temperature": 5.0, "pressure": 5.0, "gnss": 3.0}
DT = 0.02  # the 50 Hz CAN_Motor cycle


def _pairing(**kw) -> StampPairing:
    return StampPairing(TIMEOUTS, wait_s=kw.pop("wait_s", 1.0), **kw)


def _bat(i: int) -> NS:
    return NS(id=i, voltage=50.0, current=-10.0, percentage=0.8)


def _ready_ids(p: StampPairing, ready: list) -> list[tuple[float, int | None]]:
    out = []
    for t, _payload in ready:
        b = p.latest("battery", t)
        out.append((round(t, 6), None if b is None else b.id))
    return out


def test_battery_a_fraction_of_a_millisecond_early_pairs_with_its_own_cycle() -> None:
    p = _pairing()
    p.add_input("battery", 0.0, _bat(0))
    assert p.add_motor(0.0, 1.0).ready  # its battery is in: released at once
    # the motor frame of cycle 1 arrives first; the battery of cycle 1 is stamped 0.4 ms before it
    assert p.add_motor(DT, 1.0).ready == []  # its battery is not in yet: it waits
    ready = p.add_input("battery", DT - 0.0004, _bat(1))
    assert _ready_ids(p, ready) == [(DT, 1)]  # the same cycle's battery, not the previous one
    # stamped more than the tolerance before: the frame of an older cycle; the sample still waits
    assert p.add_motor(2 * DT, 1.0).ready == []
    assert p.add_input("battery", 2 * DT - PAIRING_TOLERANCE_S - 0.001, _bat(2)) == []
    assert _ready_ids(p, p.add_input("battery", 2 * DT, _bat(3))) == [(2 * DT, 3)]


def test_out_of_order_arrival_gives_the_same_pairs_as_in_order() -> None:
    n = 200
    events = [("motor", k * DT, k) for k in range(n)] + [("battery", k * DT - 0.0003, k) for k in range(n)]
    events += [("elevation", k * 10 * DT + 0.001, k) for k in range(n // 10)]

    def run(order: list) -> dict:
        p = _pairing()
        got = {}
        for kind, t, k in order:
            msg = NS(id=k, slope=0.01 * k, slope_std=0.0)
            ready = p.add_motor(t, k).ready if kind == "motor" else p.add_input(kind, t, msg)
            for tm, km in ready:
                got[km] = (p.latest("battery", tm).id, getattr(p.latest("elevation", tm), "id", None))
        for tm, km in p.flush():
            got[km] = (getattr(p.latest("battery", tm), "id", None), getattr(p.latest("elevation", tm), "id", None))
        return got

    in_order = run(sorted(events, key=lambda e: e[1]))
    # each sample's battery is its own cycle's; the slope is the latest one stamped at or before it
    expected_slope = {k: None if k == 0 else (k - 1) // 10 if k % 10 == 0 else k // 10 for k in range(n)}
    assert in_order == {k: (k, expected_slope[k]) for k in range(n)}
    # DDS delivers topics independently: motor frames up to 0.2 s ahead of their battery frames
    rng = random.Random(4)
    motors = [e for e in events if e[0] == "motor"]
    others = sorted((e for e in events if e[0] != "motor"), key=lambda e: e[1])
    shuffled = []
    while motors or others:
        src = motors if motors and (not others or (motors[0][1] <= others[0][1] + 0.2 and rng.random() < 0.6)) \
            else others
        shuffled.append(src.pop(0))
    assert shuffled != sorted(events, key=lambda e: e[1])
    assert run(shuffled) == in_order


def test_a_sample_without_battery_waits_wait_s_then_goes_without() -> None:
    p = _pairing(wait_s=0.11)
    p.add_input("battery", 0.0, _bat(0))
    assert len(p.add_motor(0.0, 0).ready) == 1
    ready = []
    for k in range(1, 7):  # the battery stops
        ready += p.add_motor(k * DT, k).ready
    assert ready == []  # the newest sample (0.12 s) is only 0.10 s after the first waiting one
    ready += p.add_motor(7 * DT, 7).ready
    # the first waiting sample goes once a newer one is wait_s (0.11 s) later: at 0.14 s
    assert [round(t, 6) for t, _ in ready] == [DT]
    assert p.latest("battery", DT).id == 0  # 20 ms old: still fresh (timeout 0.5 s)
    for k in range(7, 40):
        ready += p.add_motor(k * DT, k).ready
    stale = [t for t, _ in ready if p.latest("battery", t) is None]
    assert stale and min(stale) > 0.5  # stale input: unknown once older than its timeout, not before
    assert all(t - 0.0 > TIMEOUTS["battery"] for t in stale)


def test_a_stale_input_is_unknown_and_becomes_a_flat_road_and_no_battery() -> None:
    p = _pairing()
    p.add_input("elevation", 0.0, NS(slope=0.05, slope_std=0.001))
    p.add_input("temperature", 0.0, NS(temperature=-5.0))
    p.add_input("battery", 2.9, _bat(0))
    p.add_input("battery", 3.0, _bat(1))
    (t, v), = p.add_motor(3.0, 4.0).ready
    s = sample_at(t, v, p.inputs_at(t))
    assert s.slope == 0.0 and math.isnan(s.slope_std)  # the slope is 3 s old (timeout 2 s): flat road
    assert s.ambient_temp_k == pytest.approx(268.15)  # 3 s old temperature: fresh (timeout 5 s)
    assert s.current == 10.0 and s.voltage == 50.0
    assert p.latest("battery", 3.6) is None  # 0.6 s after the newest battery (timeout 0.5 s)


def test_clock_jump_backwards_starts_a_new_time_line() -> None:
    p = _pairing()
    for k in range(100):  # 2 s of ride at t = 1000 s
        p.add_input("battery", 1000 + k * DT, _bat(k))
        p.add_motor(1000 + k * DT, k)
    p.add_input("elevation", 1001.0, NS(slope=0.03, slope_std=0.0))
    # a repeated frame or a small step back: refused, not a jump
    r = p.add_motor(1000 + 98 * DT, 0)
    assert r.rejected and not r.clock_jump and p.rejected == 1
    assert p.latest("elevation", 1001.5) is not None
    # the clock goes back by 900 s (a new bag, a reset bus clock)
    r = p.add_motor(100.0, 0)
    assert r.rejected and r.clock_jump and p.rejected == 2 and r.ready == []
    assert p.latest("elevation", 1001.5) is None and p.latest("battery", 1001.0) is None  # old time line dropped
    # the new time line is paired on its own
    p.add_input("battery", 100.0, _bat(500))
    assert p.add_motor(100.0, 1).ready == [(100.0, 1)]
    p.add_input("battery", 100.0 + DT, _bat(501))
    (t, _), = p.add_motor(100.0 + DT, 2).ready
    assert p.latest("battery", t).id == 501
    # an input whose own clock went back drops its older history at once
    p.add_input("elevation", 100.0, NS(slope=0.0, slope_std=0.0))
    assert list(p.history["elevation"])[0][0] == 100.0 and len(p.history["elevation"]) == 1


def test_clock_jump_forwards_uses_no_input_of_before_the_jump() -> None:
    p = _pairing()
    for k in range(50):
        p.add_input("battery", k * DT, _bat(k))
        p.add_input("elevation", k * DT, NS(slope=0.02, slope_std=0.0))
        p.add_motor(k * DT, k)
    t_new = 3600.0  # an hour later (a parked car, a bag with a gap)
    r = p.add_motor(t_new, 1)
    assert not r.rejected and r.ready == []  # waits for its battery data
    (t, v), = p.add_input("battery", t_new, _bat(1000))  # its battery releases it
    s = sample_at(t, v, p.inputs_at(t))
    assert t == t_new and p.latest("battery", t).id == 1000
    assert s.slope == 0.0  # the last slope is an hour old: unknown, not carried over the jump


def test_sample_at_converts_signs_and_units() -> None:
    inputs = {"battery": NS(voltage=52.0, current=-20.0, percentage=0.75),  # ROS: negative = discharging
              "elevation": NS(slope=-0.04, slope_std=0.002), "temperature": NS(temperature=21.5),
              "pressure": NS(fluid_pressure=95_000.0), "gnss": NS(course_rad=1.2)}
    s = sample_at(5.0, 3.0, inputs)
    assert (s.t, s.speed, s.voltage, s.current, s.soc) == (5.0, 3.0, 52.0, 20.0, 0.75)  # + = discharging
    assert (s.slope, s.slope_std, s.pressure_pa, s.heading) == (-0.04, 0.002, 95_000.0, 1.2)
    assert s.ambient_temp_k == pytest.approx(294.65, abs=1e-12)
    charging = sample_at(5.0, 3.0, {"battery": NS(voltage=52.0, current=15.0, percentage=2.0)})
    assert charging.current == -15.0 and math.isnan(charging.soc)  # SOC outside 0..1: unknown
    empty = sample_at(5.0, 3.0, {"elevation": NS(slope=math.nan, slope_std=0.1), "gnss": NS(course_rad=math.nan)})
    assert math.isnan(empty.voltage) and empty.slope == 0.0 and math.isnan(empty.heading)


def test_battery_late_in_wall_time_is_still_paired_when_a_fast_replay_has_run_past_wait_s() -> None:
    """At 10x, wait_s (1 s of bus time) passes in 0.1 s of wall time: a battery topic delivered 0.5 s late
    on a loaded machine must still be paired (wall_wait_s), and a silent BMS still releases the samples."""
    now = [0.0]
    p = _pairing(wall_wait_s=2.0, clock=lambda: now[0])
    ready = []
    for i in range(100):  # 2 s of motor samples arrive at once (wall 0), their battery data not yet
        ready += p.add_motor(i * DT, 5.0).ready
    assert ready == []  # bus time says "waited long enough", wall time does not
    now[0] = 0.5
    for i in range(100):
        ready += p.add_input("battery", i * DT - 0.0003, _bat(i))
    ids = _ready_ids(p, ready)
    assert [b for _t, b in ids] == list(range(100)) and p.unpaired == 0  # each with its own cycle
    # a silent BMS: released once both the bus wait and the wall wait are over, counted as unpaired
    for i in range(100, 200):
        assert p.add_motor(i * DT, 5.0).ready == []
    now[0] = 2.6
    released = p.add_motor(200 * DT, 5.0).ready
    assert len(released) >= 100 - 51 and p.unpaired == len(released)
