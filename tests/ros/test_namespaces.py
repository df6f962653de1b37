"""Relative names (issue 15 item 2): a node in a namespace publishes and subscribes under it, so
two graphs share a domain without mixing; /diagnostics and /clock stay global; without a namespace
the names are /biro/... as before."""

from __future__ import annotations

from typing import Any

import pytest
from ros_helpers import stamp as _stamp

pytestmark = pytest.mark.ros


def test_node_topics_resolve_under_the_namespace_and_stay_biro_without(ros_context) -> None:
    from biro_dynamics.node import DynamicsNode
    from biro_elevation.node import ElevationNode

    nodes = [DynamicsNode(context=ros_context), DynamicsNode(context=ros_context, namespace="car2"),
             ElevationNode(context=ros_context, namespace="fleet/car3")]
    try:
        root, car2, car3 = nodes
        assert root.pub.topic_name == "/biro/energy"  # un-namespaced: as before
        assert {s.topic_name for s in root.subscriptions} >= {"/biro/motor", "/biro/battery", "/biro/elevation"}
        assert car2.pub.topic_name == "/car2/biro/energy"
        assert {s.topic_name for s in car2.subscriptions} >= {"/car2/biro/motor", "/car2/biro/battery"}
        assert car3.pub.topic_name == "/fleet/car3/biro/elevation"
        for n in nodes:
            assert n.diagnostics.pub.topic_name == "/diagnostics"  # global
            clock_subs = [s.topic_name for s in n.subscriptions if s.topic_name.endswith("clock")]
            assert clock_subs in ([], ["/clock"])  # rclpy's time source, when on sim time
        assert root.diagnostics.prefix == "" and car2.diagnostics.prefix == "car2/"
        assert car3.diagnostics.prefix == "fleet/car3/"
    finally:
        for n in nodes:
            n.destroy_node()


def test_two_namespaced_dynamics_nodes_in_one_domain_do_not_mix(ros_context, spin_until) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import BatteryState

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import EnergyEstimate, MotorState

    speeds = {"car1": 4.0, "car2": 11.0}
    nodes = {ns: DynamicsNode(context=ros_context, namespace=ns) for ns in speeds}
    io = Node("feeder", context=ros_context)
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {ns: (io.create_publisher(MotorState, f"/{ns}/biro/motor", qos),
                 io.create_publisher(BatteryState, f"/{ns}/biro/battery", qos)) for ns in speeds}
    got: dict[str, list[float]] = {ns: [] for ns in speeds}
    for ns in speeds:
        io.create_subscription(EnergyEstimate, f"/{ns}/biro/energy", lambda m, ns=ns: got[ns].append(m.speed_mps),
                               qos)
    root_energy: list[Any] = []
    io.create_subscription(EnergyEstimate, "/biro/energy", root_energy.append, qos)
    names: set[str] = set()
    io.create_subscription(DiagnosticArray, "/diagnostics", lambda m: names.update(s.name for s in m.status), 50)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (*nodes.values(), io):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: all(m.get_subscription_count() == 1 and b.get_subscription_count() == 1
                                   for m, b in pubs.values()), 10)
        for k in range(250):  # 5 s of each car
            t = 2000.0 + 0.02 * k
            for ns, (pm, pb) in pubs.items():
                b = _stamp(BatteryState(), t)
                b.voltage, b.current, b.percentage = 50.0, -20.0, 0.8
                pb.publish(b)
                m = _stamp(MotorState(), t)
                m.vehicle_speed_mps = speeds[ns]
                pm.publish(m)
            ex.spin_once(timeout_sec=0.0)
        spin_until(ex, lambda: all(len(v) >= 30 for v in got.values()), 20)
        spin_until(ex, lambda: {"car1/dynamics: estimate", "car2/dynamics: estimate"} <= names, 5)
    finally:
        ex.shutdown()
        for n in (*nodes.values(), io):
            n.destroy_node()
    for ns, v in got.items():
        assert v == pytest.approx([speeds[ns]] * len(v)), ns  # each car's estimate: only its own speed
    assert root_energy == []  # nothing leaks to the un-namespaced /biro/energy
