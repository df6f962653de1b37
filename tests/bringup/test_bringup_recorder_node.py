"""Recorder node in-process (fresh rclpy context) and as a process killed with kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.ros


def _publisher_node(ctx):
    from rclpy.node import Node
    from sensor_msgs.msg import BatteryState

    from biro_interfaces.msg import MotorState

    node = Node("test_pub", context=ctx)
    pm = node.create_publisher(MotorState, "/biro/motor", 50)
    pb = node.create_publisher(BatteryState, "/biro/battery", 50)
    return node, pm, pb


@pytest.mark.timeout(60)
def test_recorder_node_writes_typed_values(tmp_path: Path, ros_context, spin_until) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import BatteryState

    from biro_bringup.bagio import typestore
    from biro_bringup.recorder import RecorderNode
    from biro_interfaces.msg import MotorState

    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("flush_interval_s", value=0.1)])
    pub, pm, pb = _publisher_node(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(rec)
    ex.add_node(pub)
    try:
        spin_until(ex, lambda: pm.get_subscription_count() and pb.get_subscription_count(), 15)
        for i in range(20):
            m = MotorState(vehicle_speed_mps=1.0 + i, motor_current_left_a=-5.5, accel_pedal=0.5)
            m.header.stamp.sec = 1000 + i
            pm.publish(m)
            b = BatteryState(voltage=47.5, current=-31.25, percentage=0.8)
            b.header.stamp.sec = 1000 + i
            pb.publish(b)
            ex.spin_once(timeout_sec=0.01)
        spin_until(ex, lambda: rec.rec.counts.get("/biro/motor", 0) == 20 and rec.rec.counts.get("/biro/battery") == 20,
                   10)
    finally:
        rec.close()
        ex.shutdown()
        rec.destroy_node()
        pub.destroy_node()
    bags = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert len(bags) == 1
    with AnyReader(bags, default_typestore=typestore()) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types["/biro/motor"] == "biro_interfaces/msg/MotorState"
        assert types["/biro/battery"] == "sensor_msgs/msg/BatteryState"
        motor = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/biro/motor"]
        batt = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/biro/battery"]
    assert [m.vehicle_speed_mps for m in motor] == [1.0 + i for i in range(20)]
    assert [m.header.stamp.sec for m in motor] == [1000 + i for i in range(20)]
    assert {(m.motor_current_left_a, m.accel_pedal) for m in motor} == {(-5.5, 0.5)}
    assert len(batt) == 20
    assert all((b.voltage, b.current) == (47.5, -31.25) and b.percentage == pytest.approx(0.8) for b in batt)


@pytest.mark.timeout(60)
def test_recorder_records_discovered_topics(tmp_path: Path, ros_context, spin_until) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosbags.highlevel import AnyReader
    from std_msgs.msg import String

    from biro_bringup.bagio import typestore
    from biro_bringup.recorder import RecorderNode

    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("discover_period_s", value=0.2)])
    pub_node = Node("extra_pub", context=ros_context)
    pub = pub_node.create_publisher(String, "/extra/notes", 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(rec)
    ex.add_node(pub_node)
    try:
        spin_until(ex, lambda: "/extra/notes" in rec.subs and pub.get_subscription_count() > 0, 20)
        for i in range(5):
            pub.publish(String(data=f"note {i}"))
        # (held until a ride message gives the ride clock, or the bag closes)
        spin_until(ex, lambda: rec.rec.received.get("/extra/notes", 0) == 5, 10)
    finally:
        rec.close()
        ex.shutdown()
        rec.destroy_node()
        pub_node.destroy_node()
    with AnyReader([p for p in tmp_path.iterdir() if p.is_dir()], default_typestore=typestore()) as r:
        notes = [r.deserialize(raw, c.msgtype).data for c, _, raw in r.messages() if c.topic == "/extra/notes"]
    assert notes == [f"note {i}" for i in range(5)]


@pytest.mark.timeout(90)
def test_recorder_process_survives_kill_9(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    from biro_bringup.bagio import typestore

    out = tmp_path / "rides"
    env = dict(os.environ)
    rec = subprocess.Popen([sys.executable, "-m", "biro_bringup.recorder", "--ros-args", "-p",
                            f"output_dir:={out}", "-p", "flush_interval_s:=0.2"], env=env)
    talker = subprocess.Popen([sys.executable, "-m", "biro_bringup.testing_nodes", "--ros-args", "-p", "mode:=motor",
                               "-p", "rate_hz:=50.0"], env=env)
    try:
        deadline = time.monotonic() + 40
        count = batt_count = 0
        while count < 100 and time.monotonic() < deadline:
            time.sleep(0.3)
            for meta in out.glob("*/metadata.yaml"):
                try:
                    info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
                    n = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
                    count, batt_count = n.get("/biro/motor", 0), n.get("/biro/battery", 0)
                except (OSError, TypeError, KeyError, yaml.YAMLError):
                    pass
        assert count >= 100, "recorder did not record 100 motor messages in time"
        os.kill(rec.pid, signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        for p in (rec, talker):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    bags = [p for p in out.iterdir() if p.is_dir()]
    assert len(bags) == 1
    with AnyReader(bags, default_typestore=typestore()) as r:
        motor = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/biro/motor"]
        batt = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == "/biro/battery"]
    # what the bag said it held before the kill survives, per topic (the two streams are taken from their
    # own queues: on a loaded machine the battery one may trail the motor one by more than a few messages)
    assert len(motor) >= count and len(batt) >= batt_count > 0
    assert all(b.voltage == 48.0 and b.current == -20.0 for b in batt)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in motor]
    assert stamps == sorted(stamps)
