"""Honest parameters (issue 15 item 1): every tunable parameter of a running node, changed through
the SetParameters service (what `ros2 param set` calls), changes what the node does; a read-only
one and an out-of-range value are refused, and the node keeps its old value."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from ros_helpers import battery as _battery
from ros_helpers import motor as _motor
from ros_helpers import stamp as _stamp

pytestmark = pytest.mark.ros


class ParamClient:
    """`ros2 param set` from a test: rclpy's AsyncParameterClient on a node of its own."""

    def __init__(self, ctx: Any, executor: Any, spin_until: Any, target: str) -> None:
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient

        self.node = Node("param_setter", context=ctx)
        executor.add_node(self.node)
        self.ex, self.spin_until = executor, spin_until
        self.client = AsyncParameterClient(self.node, target)
        spin_until(executor, lambda: self.client.services_are_ready(), 10)

    def set(self, name: str, value: Any) -> Any:
        from rclpy.parameter import Parameter

        future = self.client.set_parameters([Parameter(name, value=value)])
        self.spin_until(self.ex, future.done, 10)
        return future.result().results[0]

    def close(self) -> None:
        self.ex.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def ros_setup(ros_context, spin_until):
    """(executor, make_client) for one node under test."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    clients: list[ParamClient] = []

    def client(node: Any) -> ParamClient:
        ex.add_node(node)
        c = ParamClient(ros_context, ex, spin_until, node.get_fully_qualified_name())
        clients.append(c)
        return c

    yield ex, client
    for c in clients:
        c.close()
    ex.shutdown()


def test_dynamics_every_tunable_parameter_acts_and_read_only_ones_refuse(ros_setup, ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from biro_dynamics.node import DynamicsNode
    from biro_ros.params import tunable

    state = tmp_path / "state.json"
    node = DynamicsNode(context=ros_context, parameter_overrides=[Parameter("state_file", value=str(state))])
    ex, make_client = ros_setup
    ps = make_client(node)
    published: list[float] = []
    node.publish = lambda: published.append(node.latest.t)
    clock = {"t": 1000.0}

    def drive(seconds: float, speed: float = 8.0, battery: bool = True) -> None:
        for _ in range(int(round(seconds * 50))):
            t = clock["t"]
            if battery:
                node.on_input("battery", _battery(t))
            node.on_motor(_motor(t, speed))
            clock["t"] = t + 0.02

    def rate_over(seconds: float) -> float:
        n0 = len(published)
        drive(seconds)
        ts = published[n0:]
        return (len(ts) - 1) / (ts[-1] - ts[0])

    probes: dict[str, Any] = {}

    def publish_rate() -> None:
        drive(3.0)
        assert rate_over(5.0) == pytest.approx(10.0, rel=0.05)
        assert ps.set("publish_rate_hz", 2.0).successful
        drive(1.0)
        assert rate_over(10.0) == pytest.approx(2.0, rel=0.05)  # estimates per second of bus time
    probes["publish_rate_hz"] = publish_rate

    def crew_mass() -> None:
        drive(2.0)
        before = node.latest.modeled_power_w
        assert ps.set("crew_mass_kg", 400.0).successful
        drive(2.0)
        assert node.est.crew_mass_kg == 400.0
        assert node.latest.modeled_power_w > before + 20.0  # 320 kg more rolls harder at 8 m/s
        assert ps.set("crew_mass_kg", -1.0).successful  # back to the profile's
        assert node.est.crew_mass_kg == node.model.profile.vehicle["crew_mass_kg"]
    probes["crew_mass_kg"] = crew_mass

    def save_period() -> None:
        assert ps.set("state_save_period_s", 3600.0).successful
        node._last_save = time.monotonic()
        state.unlink(missing_ok=True)
        drive(1.0)
        assert not state.exists()  # the next save is an hour away
        assert ps.set("state_save_period_s", 0.1).successful
        time.sleep(0.15)
        drive(0.1)
        assert state.exists()
    probes["state_save_period_s"] = save_period

    def timeout(param: str, key: str, make: Any) -> Any:
        def probe() -> None:
            t = clock["t"]
            node.on_input(key, make(t))
            assert node.pairing.inputs_at(t + 0.3)[key] is not None
            assert ps.set(param, 0.1).successful
            assert node.pairing.inputs_at(t + 0.3)[key] is None  # older than the new timeout: unknown
            assert ps.set(param, 60.0).successful
            assert node.pairing.inputs_at(t + 30.0)[key] is not None
        return probe

    def elevation(t: float) -> Any:
        from biro_interfaces.msg import ElevationEstimate

        e = _stamp(ElevationEstimate(), t)
        e.slope, e.slope_std = 0.05, 0.001
        return e

    def temperature(t: float) -> Any:
        from sensor_msgs.msg import Temperature

        return _stamp(Temperature(temperature=5.0), t)

    probes["battery_timeout_s"] = timeout("battery_timeout_s", "battery", _battery)
    probes["elevation_timeout_s"] = timeout("elevation_timeout_s", "elevation", elevation)
    probes["ambient_timeout_s"] = timeout("ambient_timeout_s", "temperature", temperature)

    def pairing_wait() -> None:
        drive(1.0)
        n0 = node.samples
        drive(0.5, battery=False)  # no battery data: each motor sample waits up to pairing_wait_s (1 s)
        assert node.samples == n0
        assert ps.set("pairing_wait_s", 0.1).successful
        drive(0.5, battery=False)
        assert node.samples >= n0 + 15  # now released after 0.1 s of bus time without their battery data
    probes["pairing_wait_s"] = pairing_wait

    try:
        assert set(tunable(node)) == set(probes), "every tunable parameter needs a probe here"
        for probe in probes.values():
            probe()
        for name, value in (("profile", "bmw_i3"), ("state_file", "/tmp/elsewhere.json")):
            res = ps.set(name, value)
            assert not res.successful and "read-only" in res.reason, (name, res.reason)
        assert node.get_parameter("state_file").value == str(state)
        res = ps.set("publish_rate_hz", 1000.0)
        assert not res.successful and "publish_rate_hz" in res.reason
        assert node.rate == 2.0 and node.get_parameter("publish_rate_hz").value == 2.0
    finally:
        node.destroy_node()


def test_elevation_every_tunable_parameter_reaches_what_reads_it(ros_setup, ros_context, spin_until):
    """Rates, frame_id, timeouts and diagnostics period by their effect on the output; the fusion
    parameters by the configuration the running filter reads at every step (and, for
    sigma_baro_m, by the fused estimate itself)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure

    from biro_elevation.node import FUSION_PARAMS, READ_ONLY_FUSION, ElevationNode
    from biro_interfaces.msg import ElevationEstimate
    from biro_ros.params import specs, tunable

    node = ElevationNode(context=ros_context)
    ex, make_client = ros_setup
    ps = make_client(node)
    io = Node("elevation_io", context=ros_context)
    ex.add_node(io)
    got: list[Any] = []
    diags: list[Any] = []
    io.create_subscription(ElevationEstimate, "/biro/elevation", got.append, 100)
    io.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    try:
        def baro(t: float, pa: float = 98000.0) -> None:
            node._on_pressure(_stamp(FluidPressure(fluid_pressure=pa), t))

        for k in range(20):
            node._on_motor(_motor(100.0 + 0.1 * k, 0.0))
            baro(100.0 + 0.1 * k)
        spin_until(ex, lambda: len(got) >= 5, 10)

        def count_for(seconds: float, what: list) -> int:
            n0 = len(what)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
            return len(what) - n0

        # publish_rate_hz: the least rate while the barometer is silent (the tick timer is recreated)
        assert ps.set("publish_rate_hz", 2.0).successful
        count_for(0.6, got)
        slow = count_for(2.0, got)
        assert ps.set("publish_rate_hz", 20.0).successful
        count_for(0.3, got)
        fast = count_for(2.0, got)
        assert slow <= 6 and fast >= 25, (slow, fast)
        # diagnostics_period_s: the steady-clock diagnostics timer
        mine = [0]
        io.create_subscription(DiagnosticArray, "/diagnostics", lambda m: mine.__setitem__(0, mine[0] + any(
            s.name.startswith("elevation:") for s in m.status)), 100)
        assert ps.set("diagnostics_period_s", 0.2).successful
        count_for(0.3, diags)
        n0 = mine[0]
        count_for(2.0, diags)
        assert 6 <= mine[0] - n0 <= 14
        # frame_id: the next message's
        assert ps.set("frame_id", "imu_link").successful
        baro(103.0)
        spin_until(ex, lambda: got[-1].header.frame_id == "imu_link", 5)
        # timeouts: what health() judges with
        t = node.core.t_latest
        lost = {h.name: h.level for h in node.core.health(t + 2.0)}
        assert ps.set("baro_timeout_s", 5.0).successful
        fresh = {h.name: h.level for h in node.core.health(t + 2.0)}
        assert lost["elevation: barometer"] == 2 and fresh["elevation: barometer"] < 2, (lost, fresh)  # ERROR: lost
        for name, field in (("fix_timeout_s", "fix_s"), ("motor_timeout_s", "motor_s"),
                            ("source_window_s", "source_window_s")):
            assert ps.set(name, 7.5).successful
            assert getattr(node.core.to, field) == 7.5
        # fusion: sigma_baro_m by the estimate of the same samples on a fresh filter
        def fused_std(sigma: float) -> float:
            assert ps.set("sigma_baro_m", sigma).successful
            node.core.reset("test")
            for k in range(20):
                node._on_motor(_motor(200.0 + 0.1 * k, 5.0))
                baro(200.0 + 0.1 * k, 98000.0 - k)
            return node.core.estimate().slope_std

        assert fused_std(5.0) > 5.0 * fused_std(0.05)  # a noisier barometer: a less certain slope
        cfg = node.core.cfg
        assert node.core.step.cfg is cfg and node.core.step.f.cfg is cfg  # the step and the filter read it
        checked = {"publish_rate_hz", "diagnostics_period_s", "frame_id", "baro_timeout_s", "fix_timeout_s",
                   "motor_timeout_s", "source_window_s", "sigma_baro_m"}
        table = specs(node)
        for name in sorted(set(FUSION_PARAMS) - READ_ONLY_FUSION - {"sigma_baro_m"}):
            spec, old = table[name], getattr(cfg, name)
            new = type(old)(old * 1.5 if old * 1.5 <= spec.max_value and old else (old + spec.max_value) / 2)
            if isinstance(old, int):
                new = old + 1
            assert ps.set(name, new).successful, name
            assert getattr(node.core.cfg, name) == new, name
            checked.add(name)
        assert node.core.step.baro.frozen_s == node.core.cfg.frozen_baro_s  # the gates hold copies: updated
        assert node.core.step.track.margin_m == node.core.cfg.track_margin_m
        assert checked == set(tunable(node))
        for name in ("dem_dir", "queue_depth", "init_alt_std_m", "accel_window_s"):
            res = ps.set(name, node.get_parameter(name).value)
            assert not res.successful and "read-only" in res.reason, name
        res = ps.set("sigma_baro_m", -1.0)
        assert not res.successful and "sigma_baro_m" in res.reason and math.isfinite(node.core.cfg.sigma_baro_m)
    finally:
        io.destroy_node()
        node.destroy_node()
