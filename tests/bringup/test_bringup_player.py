"""Bag player in-process: every message arrives in order with its bytes' content, at --rate pace."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_bringup_export import make_bag

pytestmark = pytest.mark.ros


@pytest.mark.timeout(60)
def test_player_replays_bag_at_rate(tmp_path: Path, ros_context, spin_until) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosgraph_msgs.msg import Clock

    from biro_bringup.bagio import typestore
    from biro_bringup.player import PlayerNode
    from biro_interfaces.msg import MotorState

    bag = make_bag(tmp_path / "rides", seconds=4.0)
    with AnyReader([bag], default_typestore=typestore()) as r:
        want = [r.deserialize(raw, c.msgtype).vehicle_speed_mps for c, _, raw in r.messages()
                if c.topic == "/biro/motor"]
        duration = r.duration / 1e9
    got: list[float] = []
    arrival: list[float] = []
    clock: list[int] = []
    sub = Node("test_sub", context=ros_context)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    sub.create_subscription(MotorState, "/biro/motor",
                            lambda m: (got.append(m.vehicle_speed_mps), arrival.append(time.monotonic())), qos)
    sub.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), 10)
    player = PlayerNode(context=ros_context, parameter_overrides=[
        Parameter("bag_path", value=str(bag)), Parameter("rate", value=4.0), Parameter("start_delay_s", value=0.2)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sub)
    ex.add_node(player)
    try:
        spin_until(ex, lambda: player.finished, 30)
        spin_until(ex, lambda: len(got) >= len(want), 5)
    finally:
        player.close()
        ex.shutdown()
        player.destroy_node()
        sub.destroy_node()
    assert got == want
    took = arrival[-1] - arrival[0]
    # never faster than 4x; slower only by load (2 shared cores), bounded loosely
    assert duration / 4.0 * 0.8 < took < duration / 4.0 * 3.0, took
    assert clock == sorted(clock) and len(clock) > 10
    assert abs(clock[-1] - clock[0] - duration * 1e9) < 0.1e9
