"""One clock for diagnostics (issue 15 item 4): on sim time at 10x, the nodes publish /diagnostics
at the 1 Hz docs/ros.md states (a steady-clock timer, not 10 per wall second), stamped with the
ride's time, and nothing before the first /clock (no arrays stamped 0)."""

from __future__ import annotations

import time
from typing import Any

import pytest

pytestmark = pytest.mark.ros

RATE = 10.0  # x real time
T0 = 1_760_000_000  # ride time of the first /clock, s


def _spin_for(ex: Any, seconds: float, each: Any = None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if each is not None:
            each()
        ex.spin_once(timeout_sec=0.01)


def test_sim_time_nodes_publish_diagnostics_at_1_hz_of_wall_time_on_the_ride_clock(ros_context, spin_until):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from biro_dynamics.node import DynamicsNode
    from biro_elevation.node import ElevationNode

    sim = [Parameter("use_sim_time", value=True)]
    nodes = {"dynamics": DynamicsNode(context=ros_context, parameter_overrides=sim),
             "elevation": ElevationNode(context=ros_context, parameter_overrides=sim)}
    io = Node("clock_source", context=ros_context)
    clock_pub = io.create_publisher(Clock, "/clock", 10)
    got: dict[str, list[tuple[float, int]]] = {name: [] for name in nodes}

    def on_diag(msg: Any) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for name in nodes:
            if any(s.name.startswith(f"{name}:") for s in msg.status):
                got[name].append((time.monotonic(), stamp))

    io.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (*nodes.values(), io):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: clock_pub.get_subscription_count() >= 2, 10)  # both nodes' time sources
        _spin_for(ex, 2.5)  # no /clock yet: their ROS time is 0
        assert got == {"dynamics": [], "elevation": []}, "arrays before the first /clock"
        assert all(n.diagnostics.skipped >= 1 for n in nodes.values())  # the timers did fire: skipped
        t_wall0 = time.monotonic()
        sent: list[float] = []

        def tick() -> None:  # the ride's clock at 10x, in 10 ms steps as the CAN bridge sends it
            t = T0 + (time.monotonic() - t_wall0) * RATE
            if not sent or t - sent[-1] >= 0.1:
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = int(t), int((t - int(t)) * 1e9)
                clock_pub.publish(msg)
                sent.append(t)

        _spin_for(ex, 5.0, tick)
        wall = time.monotonic() - t_wall0
    finally:
        ex.shutdown()
        for n in (*nodes.values(), io):
            n.destroy_node()
    ride_s = sent[-1] - sent[0]
    assert ride_s > 40.0  # 10x: about 50 s of ride in 5 s
    for name, arrays in got.items():
        # 1 Hz of wall time: ~5 in 5 s (a sim-time timer would give ~50); fewer only under heavy load
        assert 2 <= len(arrays) <= wall + 1.5, (name, len(arrays), wall)
        stamps = [s for _w, s in arrays]
        assert all(T0 <= s <= sent[-1] + 0.5 for s in stamps), (name, stamps)  # the ride's time, never 0
        assert stamps == sorted(stamps)
