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
        node.pairing.wall_wait_s = 0.0  # bus time only: drive() sends 0.5 s of bus time in no wall time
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


def _energy(t: float, distance_m: float, residual_w: float = 300.0, speed_mps: float = 8.0) -> Any:
    """EnergyEstimate as the dynamics node sends it: measured − modelled = `residual_w`, road load F·v."""
    from biro_interfaces.msg import EnergyEstimate

    m = _stamp(EnergyEstimate(), t)
    m.distance_m = distance_m
    m.modeled_power_w = 4000.0
    m.measured_power_w = 4000.0 + residual_w
    m.measured_energy_j = 4300.0 * (t - 1000.0)
    m.effect_names = ["rolling", "aero"]
    m.effect_power_w = [120.0 * speed_mps, 0.3 * speed_mps**3]
    return m


def test_predictor_every_tunable_parameter_acts_and_read_only_ones_refuse(ros_setup, ros_context, tmp_path):
    """Periods by what the node publishes and saves; the state's age limit by the restore it decides; each
    filter noise by the running filter against a copy of it that keeps the old value, fed the same samples
    (the core's LiveFeed: the code of `biro predict --ride`)."""
    import copy
    import sys
    from dataclasses import replace
    from pathlib import Path

    from rclpy.parameter import Parameter

    from biro_core.predict.online import FilterNoise
    from biro_core.routefile import write_route
    from biro_predictor.node import NOISE_PARAMS, PredictorNode
    from biro_ros.params import tunable

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "predict"))
    from virtual import route_of  # tests/predict's virtual route

    route = tmp_path / "route.csv"
    write_route(route, route_of(3000.0, stop_every_m=1000.0))
    state = tmp_path / "state.json"
    node = PredictorNode(context=ros_context, parameter_overrides=[
        Parameter("route", value=str(route)), Parameter("state_file", value=str(state))])
    ex, make_client = ros_setup
    ps = make_client(node)
    clock = {"t": 1000.0, "d": 0.0}
    road_w = 120.0 * 8.0 + 0.3 * 8.0**3  # the rolling + aero power _energy sends

    def drive(seconds: float, also: Any = None, hz: float = 10.0) -> None:
        for _ in range(int(round(seconds * hz))):
            t, d = clock["t"], clock["d"]
            node.on_energy(_energy(t, d))
            if also is not None:
                also.push(t, 300.0, road_w, d, 4300.0 * (t - 1000.0))
            clock["t"], clock["d"] = t + 1.0 / hz, d + 8.0 / hz

    def published_per_s(seconds: float) -> float:
        n0 = node.published
        drive(seconds)
        return (node.published - n0) / seconds

    probes: dict[str, Any] = {}

    def period() -> None:
        assert published_per_s(10.0) == pytest.approx(1.0, abs=0.11)  # once a second of bus time
        assert ps.set("period_s", 0.5).successful
        assert published_per_s(10.0) == pytest.approx(2.0, abs=0.11)
    probes["period_s"] = period

    def save_period() -> None:
        assert ps.set("state_save_period_s", 3600.0).successful
        node._last_save = time.monotonic()
        state.unlink(missing_ok=True)
        drive(1.0)
        assert not state.exists()
        assert ps.set("state_save_period_s", 0.5).successful
        time.sleep(0.55)
        drive(0.2)
        assert state.exists()
    probes["state_save_period_s"] = save_period

    def state_age() -> None:
        """A second node on the state file the first one saved: refused when older than max_state_age_s
        (before the noise probes, whose extreme settings drive the states out of a sane state's bounds)."""
        node._save()
        t_saved = node.feed.stamp_s
        for limit, restored in ((10.0, False), (600.0, True)):
            other = PredictorNode(context=ros_context, parameter_overrides=[
                Parameter("route", value=str(route)), Parameter("state_file", value=str(state))])
            try:
                pc = make_client(other)
                assert pc.set("max_state_age_s", limit).successful
                other.on_energy(_energy(t_saved + 30.0, 0.0))  # 30 s of bus time after the save
                assert ("rejected" not in other.restore_msg) == restored, (limit, other.restore_msg)
                assert ("30 s old" in other.restore_msg) == (not restored), other.restore_msg
            finally:
                ex.remove_node(other)
                other.destroy_node()
    probes["max_state_age_s"] = state_age

    # each noise: (factor, state index, the node's variance of that state above (+1) or below (-1) the copy's)
    effect = {"filter_q_aux_w2_per_s": (100.0, 0, 1), "filter_q_road_per_s": (100.0, 1, 1),
              "filter_q_speed_per_s": (100.0, 2, 1), "filter_r_speed": (1e-4, 2, -1)}

    def noise(name: str) -> Any:
        def probe() -> None:
            field = NOISE_PARAMS[name][0]
            feed = node.feed
            twin = copy.deepcopy(feed, {id(feed.predictor): feed.predictor, id(feed.plan): feed.plan})
            twin.refiner.noise = replace(node.noise)  # the old value stays in the copy
            factor, i, sign = effect[name]
            assert ps.set(name, getattr(FilterNoise(), field) * factor).successful
            assert getattr(node.noise, field) == getattr(FilterNoise(), field) * factor
            drive(60.0, also=twin)  # a minute: four power windows and a pace window through both filters
            p_node, p_twin = feed.refiner.kf.P[i, i], twin.refiner.kf.P[i, i]
            assert sign * (p_node - p_twin) > 0.05 * p_twin, (name, p_node, p_twin)
            if name == "filter_q_aux_w2_per_s":  # and the published interval with it
                e_node, e_twin = feed.estimate(), twin.estimate()
                assert e_node.p95_j - e_node.p05_j > e_twin.p95_j - e_twin.p05_j
        return probe
    for name in NOISE_PARAMS:
        probes[name] = noise(name)


    try:
        assert set(tunable(node)) == set(probes), "every tunable parameter needs a probe here"
        for probe in probes.values():
            probe()
        for name, value in (("route", ""), ("history", "/tmp"), ("profile", "bmw_i3"), ("family", "gbt"),
                            ("state_file", "")):
            res = ps.set(name, value)
            assert not res.successful and "read-only" in res.reason, (name, res.reason)
        res = ps.set("period_s", 0.0)
        assert not res.successful and "period_s" in res.reason and node.period == 0.5
        res = ps.set("filter_r_speed", -1.0)
        assert not res.successful and node.noise.r_speed == FilterNoise().r_speed * 1e-4
    finally:
        node.destroy_node()


def test_recorder_every_tunable_parameter_acts_and_read_only_ones_refuse(ros_setup, ros_context, spin_until,
                                                                         tmp_path):
    """Ride splitting by the bags it opens and closes, the preroll by what it keeps, the disk limits by the
    pause and resume on a fake filesystem, retention by the bags deleted, the flush period by what reaches
    the disk, discovery by the topics it subscribes."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from biro_bringup.recorder import RecorderNode
    from biro_ros.params import tunable

    out = tmp_path / "rides"
    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(out)), Parameter("discover_period_s", value=600.0)])
    old_bags = []
    for k in range(3):  # earlier rides' bags, 1 MB each (made after the start, which would repair them)
        b = out / f"ride_2020010{k + 1}T000000Z"
        b.mkdir(parents=True)
        (b / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
        (b / "data.mcap").write_bytes(b"\0" * 1_000_000)
        old_bags.append(b)
    free = {"mb": 80.0}
    node.rec.free_space = lambda _path: free["mb"]
    ex, make_client = ros_setup
    ps = make_client(node)
    clock = {"t": 1.7e9}  # 2023: the bags are named after it, after the 2020 ones

    def drive(seconds: float, speed: float) -> None:
        for _ in range(int(round(seconds * 50))):
            m = _motor(clock["t"], speed)
            node._on_raw("/biro/motor", "biro_interfaces/msg/MotorState", serialize_message(m))
            clock["t"] += 0.02

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)

    probes: dict[str, Any] = {}

    def park() -> None:
        drive(1.0, 5.0)
        assert node.rec.current is not None
        assert ps.set("park_time_s", 1.0).successful
        drive(2.0, 0.5)  # 0.5 m/s is moving at the default park_speed_mps 0.1
        assert node.rec.current is not None
        assert ps.set("park_speed_mps", 1.0).successful
        drive(1.5, 0.5)  # now 0.5 m/s is standing, and 1 s of it closes the bag
        assert node.rec.current is None and len(node.rec.bags) == 1
        drive(1.0, 5.0)  # moving again: a new bag
        assert node.rec.current is not None and len(node.rec.bags) == 2
        assert ps.set("park_time_s", 3600.0).successful
        drive(3.0, 0.0)  # standing, but an hour is needed now
        assert node.rec.current is not None
    probes["park_time_s"] = probes["park_speed_mps"] = park

    def preroll() -> None:
        assert ps.set("park_time_s", 0.5).successful
        drive(1.0, 0.0)
        assert node.rec.current is None
        assert ps.set("preroll_s", 0.5).successful
        drive(3.0, 0.0)
        short = len(node.rec._preroll)
        assert ps.set("preroll_s", 2.0).successful
        drive(3.0, 0.0)
        assert short == pytest.approx(25, abs=2) and len(node.rec._preroll) == pytest.approx(100, abs=2)
    probes["preroll_s"] = preroll

    def disk() -> None:
        drive(0.5, 5.0)
        node._flush()
        assert not node.rec.disk_full  # 80 MB free, 50 needed
        assert ps.set("min_free_mb", 90.0).successful
        node._flush()
        assert node.rec.disk_full and node.rec.current is None  # paused: the bag closed
        res = ps.set("resume_free_mb", 85.0)  # below min_free_mb: it would resume straight into a pause
        assert not res.successful and "min_free_mb" in res.reason
        assert ps.set("min_free_mb", 60.0).successful
        node._flush()
        assert node.rec.disk_full  # 80 MB free: not the 100 needed to resume
        assert ps.set("resume_free_mb", 75.0).successful
        node._flush()
        assert not node.rec.disk_full
        drive(0.5, 5.0)
        assert node.rec.current is not None  # recording again, in a new bag
    probes["min_free_mb"] = probes["resume_free_mb"] = disk

    def retention() -> None:
        assert all(b.exists() for b in old_bags)
        assert ps.set("retention_max_mb", 1.5).successful
        assert [b.exists() for b in old_bags] == [False, False, True]  # oldest first, at once
    probes["retention_max_mb"] = retention

    def flush_interval() -> None:
        """What reaches the disk: the .mcap file grows by a chunk at each flush (crash-safe writer), only then."""
        drive(0.5, 5.0)
        node._flush()
        bag = node.rec.current
        data = next(bag.glob("*.mcap"))
        assert ps.set("flush_interval_s", 30.0).successful
        size0 = data.stat().st_size
        drive(0.5, 5.0)
        spin(1.5)
        assert data.stat().st_size == size0  # nothing flushed: the next flush is 30 s away
        assert ps.set("flush_interval_s", 0.1).successful
        spin(0.5)
        assert data.stat().st_size > size0 + 25 * 40  # the 25 motor messages' chunk (and the bag notes the period)
        assert "biro_flush_interval_s: '0.1'" in (bag / "metadata.yaml").read_text()
    probes["flush_interval_s"] = flush_interval

    def discovery() -> None:
        pub_node = Node("extra_pub", context=ros_context)
        ex.add_node(pub_node)
        try:
            pub_node.create_publisher(String, "/extra/a", 10)
            spin(1.5)
            assert "/extra/a" not in node.subs  # the next look is 600 s away
            assert ps.set("discover_topics", False).successful
            assert ps.set("discover_period_s", 0.2).successful
            spin(1.5)
            assert "/extra/a" not in node.subs  # looking often, but not recording what appears
            assert ps.set("discover_topics", True).successful
            spin_until(ex, lambda: "/extra/a" in node.subs, 5)
        finally:
            ex.remove_node(pub_node)
            pub_node.destroy_node()
    probes["discover_period_s"] = probes["discover_topics"] = discovery

    try:
        assert set(tunable(node)) == set(probes), "every tunable parameter needs a probe here"
        for probe in dict.fromkeys(probes.values()):
            probe()
        for name, value in (("output_dir", str(tmp_path)), ("time_source", "receive"), ("queue_depth", 10)):
            res = ps.set(name, value)
            assert not res.successful and "read-only" in res.reason, (name, res.reason)
        res = ps.set("park_speed_mps", -1.0)
        assert not res.successful and node.rec.config.park_speed_mps == 1.0
    finally:
        node.rec.close()
        node.destroy_node()
