"""The dynamics node in-process: fed a simulated ride, it publishes the offline evaluation's energy."""

import math

import numpy as np
import pytest

from biro_core.commands.simulate import simulated_ride
from biro_core.diagnose import terminal_power
from biro_core.model import Model
from biro_core.ride import prepare_ride

pytestmark = pytest.mark.ros


def _stamp(msg, t):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


def test_dynamics_node_matches_offline(ros_context, spin_until, tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import BatteryState

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import ElevationEstimate, EnergyEstimate, MotorState

    tel, _sim, _m = simulated_ride("ece15", seed=2, noise=True)
    c = tel.columns
    state = tmp_path / "state.json"
    node = DynamicsNode(context=ros_context, parameter_overrides=[
        Parameter("state_file", value=str(state)), Parameter("publish_rate_hz", value=50.0)])
    feeder = Node("feeder", context=ros_context)
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
    pub_m = feeder.create_publisher(MotorState, "/biro/motor", qos)
    pub_b = feeder.create_publisher(BatteryState, "/biro/battery", qos)
    pub_e = feeder.create_publisher(ElevationEstimate, "/biro/elevation", qos)
    got = []
    feeder.create_subscription(EnergyEstimate, "/biro/energy", got.append, qos)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(feeder)
    try:
        spin_until(ex, lambda: pub_m.get_subscription_count() > 0 and pub_b.get_subscription_count() > 0, 10)
        for k in range(len(tel)):
            t = float(c["t_s"][k])
            b = BatteryState()
            _stamp(b, t)
            b.voltage = float(c["battery_voltage_v"][k])
            b.current = -float(c["battery_current_a"][k])  # ROS: negative when discharging
            b.percentage = float(c["soc_pct"][k]) / 100.0
            pub_b.publish(b)
            e = ElevationEstimate()
            _stamp(e, t)
            e.slope, e.slope_std = 0.0, 0.001
            pub_e.publish(e)
            m = MotorState()
            _stamp(m, t)
            m.vehicle_speed_mps = float(c["speed_mps"][k])
            pub_m.publish(m)
            spin_until(ex, lambda k=k: node.samples + node.rejected_stamps >= k + 1, 5)
        spin_until(ex, lambda: node.samples >= len(tel) - 1, 20)
        spin_until(ex, lambda: got and got[-1].header.stamp.sec >= int(c["t_s"][-1]) - 2, 10)
    finally:
        ex.shutdown()
        node.close()
        node.destroy_node()
        feeder.destroy_node()
    assert node.samples >= len(tel) - 1
    model = Model()
    pr = prepare_ride(tel, model.profile)
    pr.inputs.slope = np.zeros(len(tel))
    pr.inputs.heading = None
    pr.inputs.ambient_temp_k = None
    pr.inputs.air_density = None
    offline = terminal_power(model, pr.inputs)
    last = got[-1]
    t_last = last.header.stamp.sec + 1e-9 * last.header.stamp.nanosec
    n = int(np.searchsorted(pr.inputs.t_s, t_last + 1e-6))
    w = np.diff(pr.inputs.t_s[:n])
    e_off = float(np.sum(0.5 * (offline[1:n] + offline[: n - 1]) * w))
    assert last.modeled_energy_j == pytest.approx(e_off, rel=1e-6)
    assert 0.0 < last.modeled_soc < 0.8 and math.isfinite(last.residual_power_w)
    assert "rolling" in list(last.effect_names) and state.exists()


def test_after_a_clock_jump_back_the_node_estimates_and_publishes_on_the_new_time_line(ros_context):
    from sensor_msgs.msg import BatteryState

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import MotorState

    node = DynamicsNode(context=ros_context, parameter_overrides=[])
    published = []
    node.publish = lambda: published.append((node.latest.t, node.latest.modeled_energy_j))
    try:
        def drive(t0: float, n: int) -> None:
            for k in range(n):  # 8 m/s, 10 A at 50 V, 50 Hz
                t = t0 + 0.02 * k
                b = BatteryState()
                _stamp(b, t)
                b.voltage, b.current, b.percentage = 50.0, -10.0, 0.8
                node.on_input("battery", b)
                m = MotorState()
                _stamp(m, t)
                m.vehicle_speed_mps = 8.0
                node.on_motor(m)

        drive(1000.0, 500)  # 10 s
        n_first, e_first = len(published), published[-1][1]
        assert published[-1][0] == pytest.approx(1000.0 + 0.02 * 499 - 1.0, abs=0.11)  # 1 s late, every 0.1 s
        drive(100.0, 500)  # the bus clock restarts 900 s earlier
        assert node.rejected_stamps == 1  # the first sample of the new time line starts it
        new = published[n_first:]
        assert len(new) >= 70 and all(100.0 <= t < 111.0 for t, _e in new)  # 10 Hz on the new line at once
        assert new[-1][1] > e_first  # the energy counters carry on across the jump
    finally:
        node.destroy_node()


def test_state_is_saved_only_once_the_counters_are_sane(ros_context, tmp_path):
    """Killed before its first estimate, the node must not leave a state (SOC NaN) that its own
    restore rejects: the previous good state, or none, is what a restart should find."""
    import time

    from rclpy.parameter import Parameter
    from sensor_msgs.msg import BatteryState

    from biro_dynamics.node import DynamicsNode
    from biro_interfaces.msg import MotorState

    state = tmp_path / "state.json"
    node = DynamicsNode(context=ros_context, parameter_overrides=[
        Parameter("state_file", value=str(state)), Parameter("state_save_period_s", value=0.1)])

    def drive(t0: float, n: int) -> None:
        for k in range(n):
            t = t0 + 0.02 * k
            b = BatteryState()
            _stamp(b, t)
            b.voltage, b.current, b.percentage = 50.0, -10.0, 0.8
            node.on_input("battery", b)
            m = MotorState()
            _stamp(m, t)
            m.vehicle_speed_mps = 8.0
            node.on_motor(m)
            time.sleep(0.002)

    try:
        drive(1000.0, 40)  # 0.8 s: less than the estimate's half-window, no SOC yet
        assert math.isnan(node.est.counters.modeled_soc) and not state.exists()
        drive(1000.8, 100)
        assert state.exists() and 0.0 < node.est.counters.modeled_soc <= 1.0
    finally:
        node.destroy_node()
