"""The predictor node under an rclpy executor: biro/range once a second of bus time with the estimate of
`biro predict --ride`'s code (`online.refine`) on the same samples; physics-only without history, said on
/diagnostics; no route, no prediction.

The feeder plays the dynamics node: EnergyEstimate messages carrying the offline residual (measured −
`physics_power`) and road-load power of a prepared virtual ride, so the node must reproduce `refine` on
that ride exactly (any dropped, doubled or misplaced sample would show). The live residual of the real
dynamics node is compared in tests/bringup/test_bringup_route_advice.py.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "predict"))
from virtual import model, route_of, virtual_ride  # noqa: E402

from biro_core.numerics import cumulative_trapezoid  # noqa: E402
from biro_core.rostime import split_s  # noqa: E402
from biro_core.routefile import write_route  # noqa: E402
from biro_core.telemetry import write_telemetry  # noqa: E402

pytestmark = pytest.mark.ros
LENGTH_M = 2000.0


def _run(ros_context, spin_until, params, ride=None):
    """Start the node, play `ride` (a PreparedRide) as biro/energy, return (node, ranges, diagnostics)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_core.predict.online import physics_power
    from biro_interfaces.msg import EnergyEstimate, Range
    from biro_predictor.node import PredictorNode

    node = PredictorNode(context=ros_context, parameter_overrides=params)
    feeder = Node("feeder", context=ros_context)
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    pub = feeder.create_publisher(EnergyEstimate, "biro/energy", qos)
    got, diags = [], []
    feeder.create_subscription(Range, "biro/range", got.append, 100)
    feeder.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(feeder)
    try:
        if ride is not None:
            spin_until(ex, lambda: pub.get_subscription_count() > 0, 10)
            mp, rp = physics_power(node.feed.predictor.model, ride.inputs)
            used = cumulative_trapezoid(ride.measured_power, ride.inputs.t_s)
            for i in range(len(ride.inputs)):
                m = EnergyEstimate()
                m.header.stamp.sec, m.header.stamp.nanosec = split_s(float(ride.inputs.t_s[i]))
                m.distance_m = float(ride.distance[i])
                m.measured_power_w = float(ride.measured_power[i])
                m.modeled_power_w = float(mp[i])
                m.measured_energy_j = float(used[i])
                m.effect_names = ["rolling", "aero", "grade"]
                m.effect_power_w = [float(rp[i]), 0.0, 1e6]  # grade is no road load: it must not count
                pub.publish(m)
                spin_until(ex, lambda i=i: node.samples + node.feed.rejected >= i + 1, 5)
        spin_until(ex, lambda: diags and got, 5)
        spin_until(ex, lambda: len(got) >= node.published, 5)
    finally:
        ex.shutdown()
        node.destroy_node()
        feeder.destroy_node()
    return node, got, diags


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("predictor")
    write_route(d / "route.csv", route_of(LENGTH_M, stop_every_m=700.0))
    hist = d / "history"
    hist.mkdir()
    for s in range(3):
        write_telemetry(hist / f"ride{s}.csv", virtual_ride(s, length_m=LENGTH_M, temp_c=6.0 + 3 * s))
    return d


def test_range_each_second_of_bus_time_as_biro_predict_computes_it(ros_context, spin_until, files):
    from rclpy.parameter import Parameter

    from biro_core.predict import Predictor, history_ride
    from biro_core.predict.online import refine
    from biro_core.readers import load_ride
    from biro_core.ride import prepare_ride
    from biro_core.routefile import read_route

    tel = virtual_ride(30, length_m=LENGTH_M, heater_w=2000.0, heater_from_s=60.0)
    t = tel.column("t_s")
    ride = prepare_ride(tel.select(t <= math.floor(t[-1])), model().profile)  # ends on a whole second: a publish
    params = [Parameter("route", value=str(files / "route.csv")), Parameter("history", value=str(files / "history"))]
    node, got, diags = _run(ros_context, spin_until, params, ride)
    duration = float(ride.inputs.t_s[-1] - ride.inputs.t_s[0])
    assert abs(len(got) - (math.floor(duration) + 1)) <= 1  # once a second of bus time
    stamps = [r.header.stamp.sec + 1e-9 * r.header.stamp.nanosec for r in got]
    assert all(0.99 <= b - a <= 1.0 + 0.5 + 1e-6 for a, b in zip(stamps, stamps[1:], strict=False))
    for r in got:
        assert r.total_p05_j <= r.total_energy_j <= r.total_p95_j
        assert r.remaining_energy_j == pytest.approx(r.total_energy_j - r.used_energy_j)
        assert 0.0 <= r.fraction <= 1.0 and r.route_distance_m == pytest.approx(LENGTH_M)
        assert not r.physics_only and r.range_m > 0
    # the same numbers as biro predict's code on the same samples, learned from the same history
    m = model()
    predictor = Predictor(m).fit([history_ride(load_ride(p), m) for p in sorted((files / "history").iterdir())])
    plan = predictor.plan(read_route(files / "route.csv"))
    truth = refine(predictor, plan, ride)
    last = got[-1]
    assert last.total_energy_j == pytest.approx(truth.energy_j, rel=1e-9)
    assert last.total_p05_j == pytest.approx(truth.p05_j, rel=1e-9)
    assert last.total_p95_j == pytest.approx(truth.p95_j, rel=1e-9)
    assert last.range_m == pytest.approx(1000.0 * truth.range_km, rel=1e-9)
    status = diags[-1].status[0]
    assert status.name == "predictor: range" and "learned from 3 history ride(s)" in status.message


def test_without_history_physics_only_and_diagnostics_say_so(ros_context, spin_until, files):
    from rclpy.parameter import Parameter

    params = [Parameter("route", value=str(files / "route.csv"))]
    node, got, diags = _run(ros_context, spin_until, params)  # no sample yet: the before-the-ride prediction
    assert got and all(r.physics_only and r.used_energy_j == 0.0 and r.fraction == 0.0 for r in got)
    assert got[0].total_energy_j == pytest.approx(node.feed.plan.before.energy_j)
    status = diags[-1].status[0]
    assert status.level == bytes([1]) and "physics-only" in status.message


def test_no_route_no_range_and_diagnostics_say_why(ros_context, spin_until):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from biro_predictor.node import PredictorNode

    node = PredictorNode(context=ros_context)
    listener = Node("listener", context=ros_context)
    from diagnostic_msgs.msg import DiagnosticArray

    diags = []
    listener.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(listener)
    try:
        spin_until(ex, lambda: diags, 5)
    finally:
        ex.shutdown()
        node.destroy_node()
        listener.destroy_node()
    assert node.published == 0 and "no route" in diags[-1].status[0].message
    from biro_ros.params import tunable

    # route, history, profile, family, state_file build the prediction: read-only (tests/ros/test_parameters.py
    # changes each tunable one on a running node)
    assert not {"route", "history", "profile", "family", "state_file"} & set(tunable(node))
    assert {"period_s", "state_save_period_s", "max_state_age_s", "filter_r_speed"} <= set(tunable(node))


def test_a_missing_history_is_a_bad_parameter(ros_context, files):
    from rclpy.parameter import Parameter

    from biro_predictor.node import PredictorNode

    with pytest.raises(ValueError, match="history .*nowhere"):
        PredictorNode(context=ros_context, parameter_overrides=[Parameter("route", value=str(files / "route.csv")),
                                                                Parameter("history", value="/nowhere")])
