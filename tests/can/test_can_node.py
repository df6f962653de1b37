"""The CAN bridge node in-process: log replay to topics, live virtual bus, diagnostics, parameters,
lifecycle transitions (through its lifecycle services)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import can
import numpy as np
import pytest
from can_rides import make_ride

from biro_can_bridge.codec import WHEEL_RADIUS_M, Codec
from biro_can_bridge.synthesis import ride_to_messages, write_ride_log

pytestmark = pytest.mark.ros

TOPICS = {
    "/biro/motor": ("biro_interfaces.msg", "MotorState"),
    "/biro/battery": ("sensor_msgs.msg", "BatteryState"),
    "/biro/pressure": ("sensor_msgs.msg", "FluidPressure"),
    "/biro/ambient_temperature": ("sensor_msgs.msg", "Temperature"),
    "/biro/humidity": ("sensor_msgs.msg", "RelativeHumidity"),
    "/biro/fix": ("sensor_msgs.msg", "NavSatFix"),
    "/biro/gnss": ("biro_interfaces.msg", "GnssStatus"),
    "/biro/rental": ("biro_interfaces.msg", "RentalInfo"),
    "/diagnostics": ("diagnostic_msgs.msg", "DiagnosticArray"),
    "/clock": ("rosgraph_msgs.msg", "Clock"),
}


def _bridge(ctx, node_kwargs: dict | None = None, **params):
    from rclpy.parameter import Parameter

    from biro_can_bridge.node import CanBridgeNode

    return CanBridgeNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
                         **(node_kwargs or {}))


def _listener(ctx, got: dict[str, list]):
    import importlib

    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node = Node("can_test_listener", context=ctx)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, (mod, name) in TOPICS.items():
        cls = getattr(importlib.import_module(mod), name)
        got[topic] = []
        node.create_subscription(cls, topic, lambda m, t=topic: got[t].append(m), qos)
    return node


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def test_log_replay_publishes_every_topic_with_bus_time(ros_context, tmp_path: Path) -> None:
    from rclpy.executors import SingleThreadedExecutor

    ride = make_ride(4.0)
    ride["battery_current_a"] = np.full_like(ride["t_s"], 42.0)  # discharging
    meta = {"crew_mass_kg": "91", "ride_id": "815", "occupants": "2", "start_utc": "2020-08-27T10:00:00Z"}
    path = tmp_path / "ride.log"
    write_ride_log(path, ride, meta)
    got: dict[str, list] = {}
    listener = _listener(ros_context, got)
    # a deep queue: a stalled machine makes one poll publish many messages, none may be dropped
    bridge = _bridge(ros_context, source="log", log_path=str(path), rate=4.0, start_delay_s=0.0,
                     end_delay_s=0.3, queue_depth=5000, autostart=False)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    ex.add_node(bridge)
    bridge.trigger_configure()  # the publishers exist from here; activate once the listener matched them all
    pubs = [*bridge.pub.values(), bridge.clock_pub]
    assert _spin_until(ex, lambda: all(pub.get_subscription_count() > 0 for pub in pubs), 20.0)
    bridge.trigger_activate()
    deadline = time.monotonic() + 20.0
    try:
        while not bridge.finished and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        # drain what is in flight: everything published has arrived (a busy machine delivers late)
        _spin_until(ex, lambda: all(len(got[f"/biro/{t}"]) >= n for t, n in bridge.published.items()), 10.0)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        bridge.destroy_node()
        listener.destroy_node()
    assert bridge.finished and bridge.exit_code == 0
    # 4 s: 201 cycles of 20 ms, 41 of 100 ms, 5 of 1 s
    assert len(got["/biro/motor"]) == 201 and len(got["/biro/battery"]) == 201
    assert len(got["/biro/pressure"]) == 41 and len(got["/biro/ambient_temperature"]) == 41
    assert got["/biro/humidity"] == []  # not in the ride: sent as not available, not published
    assert len(got["/biro/fix"]) == 5 and len(got["/biro/gnss"]) == 5 and len(got["/biro/rental"]) == 5
    t0 = _t(got["/biro/battery"][0].header.stamp)
    assert t0 == pytest.approx(1598522400.0, abs=1e-6)  # stamped with bus time (the log's clock)
    bat = got["/biro/battery"][10]
    assert bat.current == pytest.approx(-42.0)  # ROS: negative = discharging
    assert bat.power_supply_status == bat.POWER_SUPPLY_STATUS_DISCHARGING
    assert bat.power_supply_technology == bat.POWER_SUPPLY_TECHNOLOGY_LIPO
    # the fields the bus does not give: BatteryState's defaults or the bridge's constants
    assert bat.header.frame_id == "base_link" and bat.location == "Biro 48 V pack" and bat.serial_number == ""
    assert bat.present is True and bat.design_capacity == pytest.approx(111.0) and bat.power_supply_health == 0
    assert list(bat.cell_temperature) == [] and list(bat.cell_voltage) == [] and math.isnan(bat.charge)
    assert got["/biro/motor"][0].header.frame_id == "base_link"
    assert got["/biro/pressure"][3].fluid_pressure > 5e4 and got["/biro/pressure"][3].variance == 0.0
    tb = _t(bat.header.stamp) - t0
    assert bat.percentage == pytest.approx((80.0 - 0.01 * tb) / 100.0, abs=1e-4)
    mot = got["/biro/motor"][50]
    tm = _t(mot.header.stamp) - t0
    v = 6.0 + 4.0 * math.sin(tm / 5.0)
    assert mot.vehicle_speed_mps == pytest.approx(v, abs=0.005)
    assert mot.wheel_speed_left_radps == pytest.approx(v / WHEEL_RADIUS_M, abs=0.02)
    assert mot.motor_torque_left_nm == pytest.approx(75.0 * math.sin(tm / 2.0), abs=0.1)
    assert math.isnan(mot.inverter_temp_left_k)
    assert 0.0 <= mot.accel_pedal <= 1.0
    stamps = [_t(m.header.stamp) for m in got["/biro/motor"]]
    assert np.all(np.diff(stamps) > 0.019) and np.all(np.diff(stamps) < 0.021)
    rental = got["/biro/rental"][0]
    assert (rental.rental_id, rental.occupants, rental.crew_mass_kg) == (815, 2, 91.0)
    gnss = got["/biro/gnss"][1]
    tg = _t(gnss.header.stamp) - t0
    assert gnss.course_rad == pytest.approx(math.radians((350.0 + 2.0 * tg) % 360.0), abs=1e-3)
    fix = got["/biro/fix"][1]
    assert fix.latitude == pytest.approx(49.8388478 + 2e-5 * tg, abs=2e-7)
    assert fix.status.status == 0 and fix.position_covariance[0] == pytest.approx((1.9 * 3.0) ** 2)
    clocks = [_t(c.clock) for c in got["/clock"]]
    assert clocks and np.all(np.diff(clocks) >= 0) and clocks[-1] == pytest.approx(stamps[-1], abs=0.01)
    names = {s.name for d in got["/diagnostics"] for s in d.status}
    assert {"can_bridge: MOTOR_L", "can_bridge: RENTAL", "can_bridge: bus"} <= names


def test_a_killed_replay_resumes_without_publishing_a_frame_twice(ros_context, tmp_path: Path) -> None:
    """A log replay with a resume file, its bridge gone without a word (kill -9: no close(), no last save)
    mid-ride, a new bridge on the same file: together they publish each motor and battery message at most
    once, in order, to the end of the log; what the first had not published by its last promise is a gap
    of at most the promise's horizon (0.5 s of wall time: 2 s of bus time at 4x); /clock never goes back;
    the file is removed at the end of the log, and a file for another log is not used."""
    from rclpy.executors import SingleThreadedExecutor

    from biro_can_bridge import resume

    path = tmp_path / "ride.log"
    write_ride_log(path, make_ride(8.0), {"start_utc": "2020-08-27T10:00:00Z"})
    rfile = tmp_path / "state" / "can_bridge_resume.json"
    got: dict[str, list] = {}
    listener = _listener(ros_context, got)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)

    def start():
        bridge = _bridge(ros_context, source="log", log_path=str(path), rate=4.0, start_delay_s=0.0, end_delay_s=0.3,
                         queue_depth=5000, autostart=False, resume_file=str(rfile))
        ex.add_node(bridge)
        bridge.trigger_configure()
        assert _spin_until(ex, lambda: all(pub.get_subscription_count() > 0 for pub in bridge.pub.values()), 20.0)
        bridge.trigger_activate()
        return bridge

    first = start()
    try:
        assert _spin_until(ex, lambda: first.published.get("motor", 0) >= 150, 20.0)  # 3 s of the 8 s ride
        assert rfile.exists() and first.resume.saves >= 1
        ex.remove_node(first)  # killed: no close(), so no exact last save; frames in flight may be lost
        first.destroy_node()
        _spin_until(ex, lambda: len(got["/biro/motor"]) >= first.published["motor"], 5.0)  # in flight: may be lost
        n_first = len(got["/biro/motor"])
        second = start()
        assert second.resumed.startswith("resumed the replay at line")
        assert _spin_until(ex, lambda: "waiting for subscribers" in second.resumed, 5.0)  # matched: it goes on
        assert _spin_until(ex, lambda: second.finished, 20.0)
        # what the second published, all of it delivered (a busy machine delivers late)
        _spin_until(ex, lambda: len(got["/biro/motor"]) >= n_first + second.published["motor"], 10.0)
    finally:
        ex.shutdown()
        listener.destroy_node()
    assert second.exit_code == 0 and not rfile.exists()
    for topic in ("/biro/motor", "/biro/battery"):
        stamps = np.array([_t(m.header.stamp) for m in got[topic]])
        assert np.all(np.diff(stamps) > 0.019), topic  # in order, none twice
        gaps = np.diff(stamps)
        assert gaps.max() <= resume.HORIZON_S * 4.0 + 0.1, topic
        assert stamps[-1] == pytest.approx(stamps[0] + 8.0, abs=0.03), topic  # to the end of the log
    assert 150 <= n_first < len(got["/biro/motor"]) < 401  # both published; 401 cycles in all, fewer: the gap
    clocks = np.array([_t(c.clock) for c in got["/clock"]])
    assert np.all(np.diff(clocks) >= 0)
    # a resume file of another log is not used: the replay starts at the first frame
    other = tmp_path / "other.log"
    write_ride_log(other, make_ride(2.0), {"start_utc": "2020-08-27T10:00:00Z"})
    resume.save(rfile, resume.ResumePoint(**resume.log_identity(other), line=300, promise_raw=1598522401.0,
                                          last_raw=1598522401.0, offset=0.0, bus_time=1598522401.0))
    third = _bridge(ros_context, source="log", log_path=str(path), autostart=False, resume_file=str(rfile))
    try:
        third.trigger_configure()
        assert "not used: it is for another log" in third.resumed
        assert third.rx.source.skipped == 0 and third.rx.source._skip is None
    finally:
        third.destroy_node()
    # resumed with nobody subscribed (the consumers' readers not matched yet): it holds, at most start_delay_s
    resume.save(rfile, resume.ResumePoint(**resume.log_identity(path), line=100, promise_raw=1598522401.0,
                                          last_raw=1598522400.5, offset=0.0, bus_time=1598522400.5))
    alone = _bridge(ros_context, source="log", log_path=str(path), rate=4.0, start_delay_s=0.6, autostart=False,
                    resume_file=str(rfile))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(alone)
    try:
        alone.trigger_configure()
        alone.trigger_activate()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.4:
            ex.spin_once(timeout_sec=0.01)
        assert alone.published == {}  # held
        assert _spin_until(ex, lambda: alone.published.get("motor", 0) > 0, 5.0)
        assert "without subscribers" in alone.resumed
        first_t = alone.rx.first_bus_time
        assert first_t > 1598522401.0 - 1e-6  # what the promise covered was skipped
    finally:
        ex.shutdown()
        alone.destroy_node()


def test_live_virtual_bus_and_stale_diagnostics(ros_context) -> None:
    from rclpy.executors import SingleThreadedExecutor

    codec = Codec()
    channel = f"biro-node-{os.getpid()}"
    got: dict[str, list] = {}
    listener = _listener(ros_context, got)
    bridge = _bridge(ros_context, source="virtual", channels=[channel], diagnostics_period_s=0.2,
                     queue_depth=5000)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    ex.add_node(bridge)
    ex.spin_once(timeout_sec=0.05)  # the bridge opens its bus on the first poll
    tx = can.Bus(interface="virtual", channel=channel)  # re-stamps with the wall clock: live bus
    msgs = ride_to_messages(make_ride(1.0, full=False), {}, codec)
    try:
        for m in msgs:  # one second of motor + battery frames, sent in real time order
            tx.send(m)
        deadline = time.monotonic() + 10.0
        while len(got["/biro/battery"]) < 51 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        # then only the BMS keeps talking: MOTOR_L must go stale in the diagnostics
        got["/diagnostics"].clear()
        t_end = time.monotonic() + 1.0
        bms = [m for m in msgs if m.arbitration_id == 0x130]
        k = 0
        while time.monotonic() < t_end:
            tx.send(bms[k % len(bms)])
            k += 1
            for _ in range(2):
                ex.spin_once(timeout_sec=0.01)
        # the bridge's bus refuses to transmit: nothing can reach the vehicle through it
        from biro_can_bridge.receiver import TransmitForbidden

        with pytest.raises(TransmitForbidden):
            bridge.rx.source.bus.send(can.Message(arbitration_id=0x110, is_extended_id=False, data=bytes(8)))
    finally:
        tx.shutdown()
        ex.shutdown()
        bridge.destroy_node()
        listener.destroy_node()
    assert len(got["/biro/battery"]) >= 51 and len(got["/biro/motor"]) == 51
    last = {s.name: s for d in got["/diagnostics"] for s in d.status}
    motor_l = last["can_bridge: MOTOR_L"]
    assert motor_l.level == bytes([3]) and motor_l.message == "stale"
    assert last["can_bridge: BMS_PACK"].level == bytes([0])
    rate = float(next(kv.value for kv in last["can_bridge: BMS_PACK"].values if kv.key == "rate_hz"))
    assert rate > 20.0


def test_bad_parameters_are_refused_with_their_name(ros_context, tmp_path: Path) -> None:
    # in a namespace of its own: a refused bridge of this test process must never be what a later
    # test's launcher finds as /can_bridge in the same domain (a whole-suite run hung on that)
    ns = {"namespace": "refused_bridge_test"}
    with pytest.raises(ValueError, match="log_path"):
        _bridge(ros_context, ns, source="log", log_path="")
    with pytest.raises(ValueError, match="log_path.*not found"):
        _bridge(ros_context, ns, source="log", log_path=str(tmp_path / "missing.log"))
    with pytest.raises(ValueError, match="'source'"):
        _bridge(ros_context, ns, source="vcan")
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a DBC")
    with pytest.raises(ValueError, match="dbc_path"):
        _bridge(ros_context, ns, source="virtual", channels=["x"], dbc_path=str(bad))


def test_node_process_exits_0_at_end_of_log_and_2_on_bad_parameter(tmp_path: Path) -> None:
    """What `biro launch --replay` relies on: the real process ends by itself, cleanly."""
    import subprocess
    import sys

    path = tmp_path / "ride.log"
    n = write_ride_log(path, make_ride(1.0), {})
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "roslog"))  # domain id and LOCALHOST from conftest
    cmd = [sys.executable, "-m", "biro_can_bridge.node", "--ros-args", "-p", "source:=log",
           "-p", f"log_path:={path}", "-p", "rate:=0.0", "-p", "start_delay_s:=0.0", "-p", "end_delay_s:=0.1",
           "-p", "subscriber_wait_s:=0.0"]  # (undeclared since the lifecycle bridge: no gate, no hidden wait)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stderr[-500:]
    assert "no subscriber to /biro/motor" not in r.stderr  # the hidden 30 s wait did not happen
    assert f"end of log: {n} frames, {n} decoded" in r.stderr
    bad = [sys.executable, "-m", "biro_can_bridge.node", "--ros-args", "-p", "source:=log",
           "-p", f"log_path:={tmp_path / 'missing.log'}"]
    r = subprocess.run(bad, capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]  # one line from run_node: "<node>: bad configuration: ..."
    assert "parameter 'log_path'" in last and "missing.log" in last


def test_bus_time_stamps_carry_into_seconds_and_clamp_at_zero() -> None:
    """Through biro_core.rostime: 1.9999999999 s is (2, 0), not (1, 999999999) as the node's own helper had it."""
    pytest.importorskip("builtin_interfaces.msg")
    from biro_can_bridge.node import stamp_msg

    cases = {1.9999999999: (2, 0), 1.25: (1, 250_000_000), 1_598_522_400.5: (1_598_522_400, 500_000_000),
             -3.0: (0, 0), math.nan: (0, 0)}
    for t, want in cases.items():
        s = stamp_msg(t)
        assert (s.sec, s.nanosec) == want, t


def _spin_until(ex, predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
    return predicate()


def test_lifecycle_transitions_publish_only_while_active_and_keep_the_bus_open(ros_context) -> None:
    """configure opens the bus, activate publishes, deactivate stops publishing with the bus still
    open (the same bus object, opened once), activate again publishes again, cleanup closes it; all
    through the node's lifecycle services, as `biro launch` drives it (biro_bringup.lifecycle)."""
    from rclpy.executors import SingleThreadedExecutor

    from biro_bringup import lifecycle

    codec = Codec()
    channel = f"biro-lifecycle-{os.getpid()}"
    got: dict[str, list] = {}
    listener = _listener(ros_context, got)
    bridge = _bridge(ros_context, source="virtual", channels=[channel], autostart=False, queue_depth=5000)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    ex.add_node(bridge)
    tx = can.Bus(interface="virtual", channel=channel)
    bms = [m for m in ride_to_messages(make_ride(2.0, full=False), {}, codec) if m.arbitration_id == 0x130]
    sent = iter(bms)

    def send(n: int) -> None:
        for _ in range(n):
            tx.send(next(sent))
        for _ in range(30):  # let the bridge poll them and the listener receive what was published
            ex.spin_once(timeout_sec=0.01)

    try:
        target = lifecycle.node_path(listener, "can_bridge")
        assert lifecycle.get_state(listener, target, executor=ex) == "unconfigured"
        assert bridge.rx is None  # nothing opened before configure
        lifecycle.change_state(listener, target, "configure", executor=ex)
        assert lifecycle.get_state(listener, target, executor=ex) == "inactive"
        source = bridge.rx.source
        bus = source.bus
        assert bus is not None and source.opened == 1  # configure opened the bus
        send(10)
        assert got["/biro/battery"] == [] and bridge.dropped_inactive == 10  # read, not published

        lifecycle.change_state(listener, target, "activate", executor=ex)
        send(10)
        assert _spin_until(ex, lambda: len(got["/biro/battery"]) == 10)

        lifecycle.change_state(listener, target, "deactivate", executor=ex)
        assert lifecycle.get_state(listener, target, executor=ex) == "inactive"
        send(10)
        assert len(got["/biro/battery"]) == 10 and bridge.dropped_inactive == 20
        assert source.bus is bus and source.opened == 1 and source.restarts == 0  # the bus stayed open

        lifecycle.change_state(listener, target, "activate", executor=ex)
        send(10)
        assert _spin_until(ex, lambda: len(got["/biro/battery"]) == 20)
        assert source.bus is bus and source.opened == 1

        lifecycle.change_state(listener, target, "deactivate", executor=ex)
        lifecycle.change_state(listener, target, "cleanup", executor=ex)
        assert source.bus is None  # cleanup closed it
        assert lifecycle.get_state(listener, target, executor=ex) == "unconfigured"
    finally:
        tx.shutdown()
        ex.shutdown()
        bridge.destroy_node()
        listener.destroy_node()


def test_a_read_covers_poll_period_of_bus_time_at_any_replay_rate_up_to_100_reads_a_second() -> None:
    """Every read wakes each subscriber, so the bridge reads poll_period_s of bus time at a time: live
    (rate 1) every poll_period_s; a replay at rate x every poll_period_s / x of wall time, until that
    would be more than 100 reads a second (then each read takes more bus time); as fast as possible: 100/s."""
    from biro_can_bridge.node import MIN_POLL_WALL_S, POLL_PERIOD_S, poll_wall_period

    assert MIN_POLL_WALL_S == pytest.approx(0.01)
    for rate in (0.25, 1.0, 2.0, 4.0):
        assert poll_wall_period(POLL_PERIOD_S, rate) * rate == pytest.approx(POLL_PERIOD_S)
    for rate in (10.0, 20.0, 1000.0, 0.0):
        assert poll_wall_period(POLL_PERIOD_S, rate) == pytest.approx(MIN_POLL_WALL_S)
    assert poll_wall_period(0.002, 1.0) == pytest.approx(0.002)  # a shorter period asked for is kept
    assert poll_wall_period(0.002, 20.0) == pytest.approx(0.002)


def test_tunable_parameters_take_effect_and_read_only_ones_are_refused(ros_context) -> None:
    """`ros2 param set` semantics (the same on_set_parameters callbacks): frame_id and
    battery_design_capacity_ah change the next message, poll_period_s and diagnostics_period_s the
    timers; source (it builds the receiver) is read-only and refused."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from biro_ros.params import tunable

    codec = Codec()
    channel = f"biro-params-{os.getpid()}"
    got: dict[str, list] = {}
    listener = _listener(ros_context, got)
    bridge = _bridge(ros_context, source="virtual", channels=[channel], queue_depth=5000)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(listener)
    ex.add_node(bridge)
    tx = can.Bus(interface="virtual", channel=channel)
    bms = iter([m for m in ride_to_messages(make_ride(2.0, full=False), {}, codec) if m.arbitration_id == 0x130])
    try:
        assert set(tunable(bridge)) == {"poll_period_s", "diagnostics_period_s", "frame_id", "gnss_frame_id",
                                        "gnss_uere_m", "battery_design_capacity_ah"}
        tx.send(next(bms))
        assert _spin_until(ex, lambda: len(got["/biro/battery"]) == 1)
        first = got["/biro/battery"][0]
        assert first.header.frame_id == "base_link" and first.design_capacity == pytest.approx(111.0)
        results = bridge.set_parameters([Parameter("frame_id", value="chassis"),
                                         Parameter("battery_design_capacity_ah", value=100.0),
                                         Parameter("poll_period_s", value=0.02),
                                         Parameter("diagnostics_period_s", value=0.5)])
        assert all(r.successful for r in results)
        tx.send(next(bms))
        assert _spin_until(ex, lambda: len(got["/biro/battery"]) == 2)
        second = got["/biro/battery"][1]
        assert second.header.frame_id == "chassis" and second.design_capacity == pytest.approx(100.0)
        assert bridge._poll_timer.timer_period_ns == 20_000_000
        assert bridge.diagnostics.period_s == 0.5 and bridge.diagnostics.timer.timer_period_ns == 500_000_000
        bad = bridge.set_parameters([Parameter("poll_period_s", value=5.0)])[0]
        assert not bad.successful and "poll_period_s" in bad.reason
        assert bridge.get_parameter("poll_period_s").value == 0.02
        ro = bridge.set_parameters([Parameter("source", value="log")])[0]
        assert not ro.successful and bridge.get_parameter("source").value == "virtual"
    finally:
        tx.shutdown()
        ex.shutdown()
        bridge.destroy_node()
        listener.destroy_node()


def test_launcher_drives_only_its_own_namespace_bridge(ros_context) -> None:
    """Two graphs in one domain: driving can_bridge under car2 leaves car1's can_bridge alone."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from biro_bringup import lifecycle
    from biro_can_bridge.node import CanBridgeNode

    bridges = {ns: CanBridgeNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter("source", value="virtual"), Parameter("channels", value=[f"biro-ns-{ns}-{os.getpid()}"]),
        Parameter("autostart", value=False)]) for ns in ("car1", "car2")}
    driver = Node("biro_launch_test", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (driver, *bridges.values()):
        ex.add_node(n)
    try:
        steps: list[str] = []
        target = lifecycle.activate_when_ready(driver, "can_bridge", lambda: steps.append("consumers ready"),
                                               namespace="car2", report=steps.append, executor=ex)
        assert target == "/car2/can_bridge"
        assert bridges["car2"].state_label() == "active" and bridges["car1"].state_label() == "unconfigured"
        assert steps[0].startswith("can_bridge configured") and steps[1] == "consumers ready"  # buses open first
        with pytest.raises(lifecycle.LifecycleError, match="/car3"):
            lifecycle.node_path(driver, "can_bridge", timeout_s=0.2, namespace="car3")
    finally:
        ex.shutdown()
        for n in (driver, *bridges.values()):
            n.destroy_node()
