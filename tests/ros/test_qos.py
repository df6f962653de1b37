"""QoS (docs/ros.md conventions): the graph publishes reliable, volatile, keep-last, so the
subscribers ROS tools create by default (rclpy depth 10 reliable; rviz/Foxglove sensor-data
best effort) both connect and receive."""

from __future__ import annotations

import pytest
from ros_helpers import drive

pytestmark = pytest.mark.ros


def test_default_and_sensor_data_subscribers_receive_the_energy(ros_context, spin_until) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy, qos_profile_sensor_data

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import EnergyEstimate

    node = DynamicsNode(context=ros_context)
    qos = node.pub.qos_profile
    assert (qos.reliability, qos.durability, qos.history) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_LAST)
    tool = Node("a_ros_tool", context=ros_context)
    default: list = []
    sensor: list = []
    tool.create_subscription(EnergyEstimate, "/biro/energy", default.append, 10)  # `ros2 topic echo` style
    tool.create_subscription(EnergyEstimate, "/biro/energy", sensor.append, qos_profile_sensor_data)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(tool)
    try:
        spin_until(ex, lambda: node.pub.get_subscription_count() == 2, 10)
        drive(node, 300.0, 150, speed=6.0, each=lambda: [ex.spin_once(timeout_sec=0.0) for _ in range(3)])
        spin_until(ex, lambda: len(default) >= 15 and len(sensor) >= 5, 10)
    finally:
        ex.shutdown()
        node.destroy_node()
        tool.destroy_node()
    # (paced above: the sensor-data profile keeps only the last 5)
    assert default[-1].speed_mps == pytest.approx(6.0)
