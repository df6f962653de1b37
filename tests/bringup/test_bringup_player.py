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


@pytest.mark.timeout(60)
def test_player_rate_is_tunable_while_it_plays(tmp_path: Path, ros_context, spin_until) -> None:
    """`ros2 param set /bag_player rate 8` during a replay at 0.5x: the rest plays at 8x, from where
    it was (nothing skipped, nothing repeated); a read-only parameter is refused."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_bringup.player import PlayerNode
    from biro_interfaces.msg import MotorState

    bag = make_bag(tmp_path / "rides", seconds=4.0)
    got: list[float] = []
    arrival: list[float] = []
    sub = Node("test_sub", context=ros_context)
    sub.create_subscription(MotorState, "/biro/motor", lambda m: (got.append(m.header.stamp.sec + 1e-9 *
                            m.header.stamp.nanosec), arrival.append(time.monotonic())),
                            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    player = PlayerNode(context=ros_context, parameter_overrides=[
        Parameter("bag_path", value=str(bag)), Parameter("rate", value=0.5), Parameter("start_delay_s", value=0.2)])
    client = AsyncParameterClient(sub, "/bag_player")
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sub)
    ex.add_node(player)

    def set_param(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        spin_until(ex, future.done, 10)
        return future.result().results[0]

    try:
        spin_until(ex, client.services_are_ready, 10)
        spin_until(ex, lambda: len(got) >= 10, 20)  # 10 samples of 50 Hz at 0.5x: 0.4 s in
        t_set = time.monotonic()
        assert set_param("rate", 8.0).successful
        spin_until(ex, lambda: player.finished, 30)
        spin_until(ex, lambda: len(got) >= 200, 5)
        refused = set_param("bag_path", "/elsewhere")
    finally:
        player.close()
        ex.shutdown()
        player.destroy_node()
        sub.destroy_node()
    assert got == sorted(got) and len(got) == len(set(got)) == 200  # every sample once, in order
    rest = arrival[-1] - t_set
    # ~3.5 s of bag left: 7 s at 0.5x, 0.44 s at 8x (slower only by load)
    assert rest < 3.0, rest
    assert not refused.successful and "read-only" in refused.reason
