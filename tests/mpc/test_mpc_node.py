"""The mpc node under an rclpy executor: advice at >= 5 Hz of bus time on a route, none without one
(and /diagnostics says why)."""

from __future__ import annotations

import numpy as np
import pytest

from biro_core.rostime import split_s

pytestmark = pytest.mark.ros


def _stamp(msg, t):
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_s(t)


def _drive(ros_context, spin_until, params, seconds: float):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_interfaces.msg import Advice, MotorState
    from biro_mpc.node import MpcNode

    # lockstep with the feeder, slower than real time on a busy machine: no catch-up (tested below on its own)
    node = MpcNode(context=ros_context, parameter_overrides=[*params, Parameter("catch_up_periods", value=0.0)])
    feeder = Node("feeder", context=ros_context)
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    pub = feeder.create_publisher(MotorState, "biro/motor", qos)
    got, diags = [], []
    feeder.create_subscription(Advice, "biro/advice", got.append, 10)
    feeder.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(feeder)
    try:
        spin_until(ex, lambda: pub.get_subscription_count() > 0, 10)
        v = 0.0
        for k in range(1, int(seconds / 0.02) + 1):  # 50 Hz motor frames of bus time
            v = min(8.0, v + 0.02 * 0.8)
            t = 0.02 * k
            m = MotorState()
            _stamp(m, t)
            m.vehicle_speed_mps = v
            pub.publish(m)
            spin_until(ex, lambda k=k: node.frames >= k, 5)  # as fast as the node takes them
        spin_until(ex, lambda: diags, 5)
        spin_until(ex, lambda: len(got) >= node.published, 5)
    finally:
        ex.shutdown()
        node.destroy_node()
        feeder.destroy_node()
    return node, got, diags


def test_advice_at_5_hz_of_bus_time_on_a_route(ros_context, spin_until, tmp_path, route_text):
    from rclpy.parameter import Parameter

    route = tmp_path / "route.csv"
    route.write_text(route_text, encoding="utf-8")
    params = [Parameter("route", value=str(route)), Parameter("horizon_s", value=6.0),
              Parameter("budget_ms", value=2000.0)]
    node, got, diags = _drive(ros_context, spin_until, params, seconds=12.0)
    stamps = np.array([a.header.stamp.sec + 1e-9 * a.header.stamp.nanosec for a in got])
    assert len(got) >= 5 * 12 - 2 and np.all(np.diff(stamps) <= 0.2 + 0.021)
    assert all(a.mode == "eco" and len(a.horizon_speed_mps) >= 2 for a in got)
    assert got[-1].distance_m == pytest.approx(node.distance, abs=2.0) and node.distance > 40.0
    status = diags[-1].status[0]
    assert status.name == "mpc: advice"
    assert {kv.key for kv in status.values} >= {"solve_ms_median", "solve_ms_p99", "failures"}


def test_no_route_no_advice_and_diagnostics_say_why(ros_context, spin_until):
    node, got, diags = _drive(ros_context, spin_until, [], seconds=1.0)
    assert not got and node.published == 0
    assert "no route" in diags[-1].status[0].message


def test_solves_over_budget_give_the_fallback_and_a_diagnostic(ros_context, spin_until, tmp_path, route_text):
    from rclpy.parameter import Parameter

    route = tmp_path / "route.csv"
    route.write_text(route_text, encoding="utf-8")
    params = [Parameter("route", value=str(route)), Parameter("budget_ms", value=1.0)]  # no eco solve is that fast
    node, got, diags = _drive(ros_context, spin_until, params, seconds=2.0)
    assert got and all(a.fallback for a in got)
    assert node.advisor.stats.failures == len(got)
    status = diags[-1].status[0]
    assert status.level == bytes([1]) and "failed solves" in status.message and "budget" in status.message


@pytest.fixture
def tuned(ros_context, spin_until, tmp_path, route_text):
    """A running mpc node on the test route and `set(name, value)`: `ros2 param set` through the SetParameters
    service (rclpy's parameter client on a node of its own); `advise(speed, distance, t)` runs one advice
    instant (the messages themselves, no DDS needed) and returns the Advice published."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from biro_mpc.node import MpcNode

    route = tmp_path / "route.csv"
    route.write_text(route_text, encoding="utf-8")
    node = MpcNode(context=ros_context, parameter_overrides=[Parameter("route", value=str(route)),
                                                             Parameter("budget_ms", value=5000.0)])
    setter = Node("param_setter", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(setter)
    client = AsyncParameterClient(setter, node.get_fully_qualified_name())
    spin_until(ex, client.services_are_ready, 10)
    sent: list = []
    node.pub.publish = sent.append

    def set_param(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        spin_until(ex, future.done, 10)
        return future.result().results[0]

    def advise(speed, distance, t):
        node.distance = distance
        node.publish(t, speed)
        return sent[-1]

    try:
        yield node, set_param, advise, sent
    finally:
        ex.shutdown()
        setter.destroy_node()
        node.destroy_node()


CRUISE_MPS = 8.33  # the test route's limit before its stop line at 300 m


def test_tunable_and_read_only_parameters(tuned):
    from biro_ros.params import tunable

    node, set_param, _, _ = tuned
    assert sorted(tunable(node)) == ["accel_weight", "band_kmh", "budget_ms", "catch_up_periods", "catch_up_wall_s",
                                     "force_change_weight", "horizon_s", "mode", "rate_hz"]
    for name, value in (("route", ""), ("profile", "bmw_i3"), ("dt_s", 0.1)):  # read-only: refused, unchanged
        assert not set_param(name, value).successful
    assert node.advisor.dt == 0.2
    assert not set_param("rate_hz", 500.0).successful and node.rate == 5.0  # outside its range
    assert not set_param("mode", "sport").successful and node.advisor.mode == "eco"
    assert not set_param("horizon_s", 0.3).successful and node.advisor.horizon_s == 10.0
    assert not set_param("horizon_s", 0.6).successful and node.advisor.horizon_s == 10.0  # eco needs >= 1 s
    assert set_param("mode", "track").successful and set_param("horizon_s", 0.6).successful  # track does not
    assert not set_param("mode", "eco").successful and node.advisor.mode == "track"  # not with that horizon


def test_band_kmh_narrows_the_advice_at_once(tuned):
    node, set_param, advise, _ = tuned
    wide = np.asarray(advise(7.0, 100.0, 10.0).horizon_speed_mps)
    assert set_param("band_kmh", 1.0).successful
    narrow = np.asarray(advise(7.0, 100.0, 10.2).horizon_speed_mps)
    # from 7 m/s, below both bands: once regained (the last half of the 10 s horizon), the plan keeps the band
    # it was given; with ±3 km/h the eco plan rides its lower part, which ±1 km/h forbids
    assert np.all(np.abs(narrow[25:] - CRUISE_MPS) <= 1.0 / 3.6 + 1e-6)
    assert np.all(np.abs(wide[25:] - CRUISE_MPS) <= 3.0 / 3.6 + 1e-6)
    assert np.max(np.abs(wide[25:] - CRUISE_MPS)) > 1.0 / 3.6 + 0.05


def test_mode_horizon_and_weights_rebuild_the_controller(tuned):
    node, set_param, advise, _ = tuned
    eco = advise(7.0, 100.0, 10.0)
    assert eco.mode == "eco" and len(eco.horizon_speed_mps) == 51  # 10 s at 0.2 s
    assert set_param("horizon_s", 4.0).successful
    short = advise(7.0, 100.0, 10.2)
    assert len(short.horizon_speed_mps) == 21 and not short.fallback

    # the acceleration weight: a much higher one makes the plan within the band far smoother (Σ a², what it prices)
    assert set_param("horizon_s", 10.0).successful
    soft = np.diff(advise(7.8, 100.0, 10.4).horizon_speed_mps) / 0.2
    assert set_param("accel_weight", 20000.0).successful
    gentle = np.diff(advise(7.8, 100.0, 10.6).horizon_speed_mps) / 0.2
    assert np.sum(gentle**2) < 0.5 * np.sum(soft**2)

    # track: follows the route's speed (the eco plan from 7 m/s stays in the band's lower part)
    assert set_param("mode", "track").successful
    track = advise(8.0, 100.0, 10.8)
    assert track.mode == "track"
    assert np.max(np.abs(np.asarray(track.horizon_speed_mps[25:]) - CRUISE_MPS)) < 0.05
    # its force-change weight: a heavy one smooths the pedal, so the plan closes a speed gap more slowly
    quick = np.asarray(advise(6.0, 100.0, 11.0).horizon_speed_mps)
    assert set_param("force_change_weight", 50.0).successful
    slow = np.asarray(advise(6.0, 100.0, 11.2).horizon_speed_mps)
    assert np.abs(slow[20] - CRUISE_MPS) > np.abs(quick[20] - CRUISE_MPS) + 0.1


def test_rate_budget_and_catch_up_take_effect(tuned):
    node, set_param, _, sent = tuned
    assert set_param("rate_hz", 2.0).successful
    for k in range(1, 251):  # 5 s of 50 Hz motor frames at 6 m/s
        node.take_motor(0.02 * k, 6.0)
    assert len(sent) in (10, 11)  # 2 per second of bus time, not 5
    assert set_param("budget_ms", 1.0).successful  # no eco solve is that fast: every advice falls back
    node.publish(6.0, 6.0)
    assert sent[-1].fallback and node.advisor.stats.failures == 1
    assert set_param("budget_ms", 5000.0).successful
    assert set_param("catch_up_periods", 0.0).successful  # 0: always solve, even far behind the bus
    skipped = node.advisor.stats.skipped
    node.publish(6.2, 6.0, behind_s=30.0)
    assert not sent[-1].fallback and node.advisor.stats.skipped == skipped
    # 3 s of bus time behind (6 periods at 2 Hz) but 0.1 s of wall time (a 30x replay): under catch_up_wall_s
    # (0.25) it solves, over a lowered one it advises from the shifted plan
    assert set_param("catch_up_periods", 2.0).successful
    node.publish(6.4, 6.0, behind_s=3.0, behind_wall_s=0.1)
    assert not sent[-1].fallback and node.advisor.stats.skipped == skipped
    assert set_param("catch_up_wall_s", 0.05).successful
    node.publish(6.6, 6.0, behind_s=3.0, behind_wall_s=0.1)
    assert sent[-1].fallback and node.advisor.stats.skipped == skipped + 1


def test_replay_rate_reads_bus_time_against_the_steady_clock():
    from biro_core.mpc.advisor import ReplayRate

    rr = ReplayRate()
    assert rr.update(100.0, 0.0) == 1.0  # no clock yet
    rates = [rr.update(100.0 + 0.02 * k, 5000.0 + 0.2 * k) for k in range(200)]  # bus time 10x the steady clock
    assert rates[-1] == pytest.approx(10.0)
    assert rr.update(104.5, 10.0) == pytest.approx(10.0)  # a new time line: measured again from there
    assert rr.update(106.0, 11.5) == pytest.approx(1.0)  # then 1x


def test_behind_the_bus_it_advises_from_the_shifted_plan_without_a_solve(ros_context, tmp_path, route_text):
    from rclpy.parameter import Parameter

    from biro_mpc.node import MpcNode

    route = tmp_path / "route.csv"
    route.write_text(route_text, encoding="utf-8")
    node = MpcNode(context=ros_context, parameter_overrides=[Parameter("route", value=str(route)),
                                                             Parameter("budget_ms", value=5000.0)])
    sent = []
    node.pub.publish = sent.append  # the messages themselves, no DDS needed
    try:
        node.publish(10.0, 5.0)  # on time: a solve
        node.publish(10.2, 5.0, behind_s=3.0)  # 3 s behind (> 2 periods of 0.2 s): the plan shifted by one step
        node.publish(10.4, 5.0, behind_s=0.1)  # caught up: a solve again
    finally:
        node.destroy_node()
    first, late, again = sent
    assert not first.fallback and late.fallback and not again.fallback
    assert late.horizon_speed_mps[0] == pytest.approx(first.horizon_speed_mps[1])  # one 0.2 s step on
    assert node.advisor.stats.skipped == 1 and node.advisor.stats.steps == 2 and node.advisor.stats.failures == 0
    status = node.statuses()[0]
    assert "without a solve" in status.message and status.level == bytes([1])


def test_bus_lag_ignores_a_constant_clock_offset_and_slow_drift_but_sees_a_backlog():
    from biro_core.mpc.advisor import BusLag

    lag = BusLag()
    offset = 1.7e9  # the receiving clock (wall time) against bus time starting at 0
    assert lag.update(0.0, 5.0) == 0.0  # no clock yet (sim time before /clock)
    t = np.arange(0.0, 3600.0, 0.02)
    drift = 50e-6 * t  # a 50 ppm crystal: 0.18 s after an hour
    seen = [lag.update(offset + tk + dk, tk) for tk, dk in zip(t, drift, strict=True)]
    assert max(seen) < 0.01
    late = offset + 3600.0 + drift[-1]
    backlog = [lag.update(late + 0.5 * k, 3600.0 + 0.02 * k) for k in range(1, 11)]  # 25x too slow
    assert backlog[-1] == pytest.approx(10 * 0.48, abs=0.05)
    lag.reset()
    assert lag.update(10.0, 9.0) == 0.0  # a new time line: its own floor
