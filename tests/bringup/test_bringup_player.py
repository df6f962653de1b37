"""Bag player in-process: every message arrives in order with its bytes' content, at --rate pace."""

from __future__ import annotations

import subprocess
import sys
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


def _player(bag: Path, resume: Path, rate: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "biro_bringup.player", "--ros-args", "-p", f"bag_path:={bag}",
                             "-p", f"rate:={rate}", "-p", "start_delay_s:=0.2", "-p", f"resume_file:={resume}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)


@pytest.mark.timeout(120)
def test_a_killed_player_resumes_the_bag_without_playing_a_message_twice(tmp_path: Path, ros_context,
                                                                          spin_until) -> None:
    """kill -9 of the player mid-bag, then a new player with the same resume file: it skips what the
    killed one may have published (its promise, saved before publishing), so no /biro/motor stamp
    arrives twice, everything after the promise arrives, the messages lost are at most the promise's
    horizon (0.5 s of wall time = 1 s of bag time at 2x) plus what the kill caught in flight, /clock
    never goes back, and the file is gone after the end of the bag (the next replay starts at the start)."""
    import json

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import BatteryState

    from biro_bringup.bagio import typestore
    from biro_bringup.player import RESUME_HORIZON_S
    from biro_interfaces.msg import MotorState

    rate = 2.0
    bag = make_bag(tmp_path / "rides", seconds=20.0)
    with AnyReader([bag], default_typestore=typestore()) as r:  # (log time, header stamp), ns
        motor = [(t, (m := r.deserialize(raw, c.msgtype)).header.stamp.sec * 10**9 + m.header.stamp.nanosec)
                 for c, t, raw in r.messages() if c.topic == "/biro/motor"]
    want = [st for _t, st in motor]
    log_time = dict((st, t) for t, st in motor)
    resume = tmp_path / "run" / "bag_player_resume.json"
    got: list[int] = []  # the header stamp of each /biro/motor received
    clock: list[int] = []
    sub = Node("test_resume_sub", context=ros_context)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    sub.create_subscription(MotorState, "/biro/motor",
                            lambda m: got.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), qos)
    sub.create_subscription(BatteryState, "/biro/battery", lambda m: None, qos)
    sub.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sub)
    procs = [_player(bag, resume, rate)]
    try:
        spin_until(ex, lambda: len(got) >= 200, 60)  # 4 s of the 20 s bag
        procs[0].kill()
        procs[0].wait(timeout=10)
        before = list(got)
        promise = json.loads(resume.read_text())["promise_ns"]
        procs.append(_player(bag, resume, rate))
        spin_until(ex, lambda: procs[1].poll() is not None, 60)
        spin_until(ex, lambda: got and got[-1] == want[-1], 10)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        ex.shutdown()
        sub.destroy_node()
    out = procs[1].stdout.read()
    assert procs[1].returncode == 0, out
    assert "resumed the replay" in out, out
    stamps = [(t - want[0]) / 1e9 for t in got]  # (readable in a failure)
    assert len(got) == len(set(got)), f"stamps twice: {sorted(t for t in set(got) if got.count(t) > 1)[:5]}"
    assert got == sorted(got)
    after = got[len(before):]
    assert after and log_time[after[0]] > promise >= log_time[before[-1]]
    assert after == [st for t, st in motor if t > promise]  # all of the rest, once
    lost_s = (promise - log_time[before[-1]]) / 1e9
    assert lost_s <= RESUME_HORIZON_S * rate + 0.5, (lost_s, stamps[len(before) - 3:len(before) + 3])
    assert clock == sorted(clock)
    assert not resume.exists()


def test_a_resume_file_of_another_bag_or_of_a_changed_bag_is_not_used(tmp_path: Path) -> None:
    from biro_bringup.player import BagResumeWriter, load_resume

    a, b = make_bag(tmp_path / "a", seconds=1.0), make_bag(tmp_path / "b", seconds=1.0)
    f = tmp_path / "resume.json"
    w = BagResumeWriter(f, a, horizon_ns=10**9)
    for t in range(0, 5 * 10**9, 10**8):  # 5 s of messages at 10 Hz: a new promise when one passes the last
        w.before_publish(t, t)
    assert w.saves == 5 and w.promise_ns == 5_400_000_000  # saved at 0, 1.1, 2.2, 3.3 and 4.4 s
    point, why = load_resume(f, a)
    assert point is not None and point.promise_ns == w.promise_ns and why == ""
    assert load_resume(f, b)[0] is None and "another bag" in load_resume(f, b)[1]
    (a / "metadata.yaml").write_text((a / "metadata.yaml").read_text() + "\n")  # the bag changed
    assert load_resume(f, a)[0] is None
    f.write_text("{not json")
    assert load_resume(f, a)[0] is None and "unreadable" in load_resume(f, a)[1]
