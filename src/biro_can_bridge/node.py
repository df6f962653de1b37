"""CAN bridge node: thin rclpy glue over receiver.Receiver and convert.py.

Reads the Biro's buses (SocketCAN live, a replayed candump/asc/blf log, or python-can virtual /
udp_multicast buses for tests) and publishes the graph's topics, stamped with bus time:
/biro/motor, /biro/battery, /biro/pressure, /biro/ambient_temperature, /biro/humidity, /biro/fix,
/biro/gnss, /biro/rental, /diagnostics (1 Hz) and, replaying a log with publish_clock, /clock.
Topic names are relative (`biro/motor`: under a namespace /NS/biro/motor); /diagnostics and /clock
are global. A lifecycle node (configure opens the buses, activate publishes, see CanBridgeNode).
Parameters: config/can_bridge.yaml (every one documented there). It never transmits on a bus.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State as LifecycleState
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_can_bridge import convert, resume
from biro_can_bridge.codec import Codec
from biro_can_bridge.receiver import BusSource, LogSource, MultiSource, Receiver, Sample, open_bus
from biro_can_bridge.timeouts import default_timeouts
from biro_core.errors import BiroInputError
from biro_core.rostime import split_s
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

SOURCES = ("socketcan", "log", "virtual", "udp_multicast")
RESUME_AWAIT_TOPICS = ("motor", "battery")  # a resumed replay waits for a subscriber on each (the graph's consumers)
# Every read publishes what came since the last one, and every publication wakes each subscriber's
# process: on a two-core computer those wake-ups, not the decoding, are most of the graph's CPU. 50 ms
# of bus time per read (the 20 ms motor cycle came 2-3 times) halves the CPU of every node against
# 10 ms (docs/performance.md) and adds at most 50 ms to a 10 Hz estimate that is 1 s late by design.
POLL_PERIOD_S = 0.05
MIN_POLL_WALL_S = 0.01  # a fast replay reads at most 100 times a second (then more bus time per read)


def poll_wall_period(poll_period_s: float, rate: float) -> float:
    """Wall seconds between reads: `poll_period_s` of bus time at the replay `rate` (1 live; 0 = as fast as
    possible), but never shorter than MIN_POLL_WALL_S unless `poll_period_s` itself is."""
    floor = min(poll_period_s, MIN_POLL_WALL_S)
    return max(poll_period_s / rate, floor) if rate > 0 else floor


def stamp_msg(t: float) -> Any:
    """Bus time (s) -> builtin_interfaces/Time (clamped at 0: ROS time cannot be negative)."""
    from builtin_interfaces.msg import Time

    sec, nsec = split_s(t)
    return Time(sec=sec, nanosec=nsec)


def build_source(kind: str, channels: list[str], log_path: str, rate: float, backoff_s: float,
                 backoff_max_s: float) -> Any:
    """The receiver's frame source for the `source` parameter (raises ValueError naming the problem)."""
    if kind == "log":
        if not log_path:
            raise ValueError("parameter 'log_path' is empty but source is 'log'")
        try:
            return LogSource(Path(log_path), rate=rate)
        except BiroInputError as exc:
            raise ValueError(f"parameter 'log_path': {exc}") from exc
    if not channels:
        raise ValueError(f"parameter 'channels' is empty but source is {kind!r}")
    interface = {"socketcan": "socketcan", "virtual": "virtual", "udp_multicast": "udp_multicast"}[kind]
    srcs = [
        BusSource(lambda ch=ch: open_bus(interface, ch), name=f"{interface}:{ch}",
                  backoff_s=backoff_s, backoff_max_s=backoff_max_s)
        for ch in channels
    ]
    return srcs[0] if len(srcs) == 1 else MultiSource(srcs)


class CanBridgeNode(LifecycleNode):
    """A managed (lifecycle) node, like ros2_socketcan's bridge; all decoding is in the pure modules.

    - configure: load the DBC, build the receiver, open the buses (one that cannot be opened yet is
      retried with back-off: the car's CAN may come up later) or the log, create the publishers;
    - activate: publish (a replay starts `start_delay_s` later, for DDS endpoint matching);
    - deactivate: stop publishing, keep the buses open (live frames are read and dropped, counted
      in /diagnostics; a log replay pauses);
    - cleanup / shutdown: close the buses.

    `autostart` (default true) configures and activates at start-up, so the node runs on its own
    (`ros2 run`, tests); `biro launch` sets it false and drives the transitions itself through
    the lifecycle services (biro_bringup.lifecycle), activating once the consumers are ready.
    Publishing is gated by the lifecycle state itself: no hand-made subscriber-count gate.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("can_bridge", **kwargs)
        self.finished = False
        self.exit_code = 0
        self.published: dict[str, int] = {}
        self.dropped_inactive = 0  # live frames read while inactive (bus kept open, not published)
        self.rx: Receiver | None = None
        self.codec: Codec | None = None
        self.replay = False
        self.pub: dict[str, Any] = {}
        self.clock_pub: Any = None
        self._poll_timer: Any = None
        self._end_at: float | None = None
        self._start_at = math.inf
        self._await_subscribers: tuple[float, float] | None = None  # a resumed replay: (since, until) wall time
        self._last_clock = math.nan
        self.configure_error = ""
        self.resume: resume.ResumeWriter | None = None
        self.resumed = ""  # "resumed the replay at line N (bus time T)", or why a resume file was not used
        try:
            self.p = self._declare_parameters()
            self.diagnostics = diag.DiagnosticsPublisher(self, self._statuses,
                                                         period_s=self.p["diagnostics_period_s"],
                                                         stamp=self._diagnostics_stamp)
            if self.p["autostart"]:
                self.trigger_configure()
                if self.state_label() != "inactive":
                    raise ValueError(self.configure_error or "configure failed")
                self.trigger_activate()
        except Exception:
            # a refused configuration must not leave a half-made node behind: its lifecycle services
            # would stay discoverable under this name and answer for a later bridge of the same name
            self.destroy_node()
            raise

    def state_label(self) -> str:
        """unconfigured / inactive / active / finalized (the lifecycle primary state)."""
        return self._state_machine.current_state[1]

    def _declare_parameters(self) -> dict[str, Any]:
        d = declare

        def tunable(name: str) -> Any:
            return lambda value: self.p.__setitem__(name, value)

        return {
            # read at configure (they build the receiver and its source): read-only
            "autostart": d(self, "autostart", True, "configure and activate at start-up; false: wait for "
                           "the lifecycle transitions (biro launch drives them)"),
            "source": d(self, "source", "socketcan", "where frames come from", choices=SOURCES),
            "channels": d(self, "channels", ["can0", "can1"],
                          "bus channels: SocketCAN interfaces, virtual channel names or multicast groups"),
            "log_path": d(self, "log_path", "", "candump .log / .asc / .blf to replay when source is 'log'"),
            "rate": d(self, "rate", 1.0, "replay speed, x real time; 0 = as fast as possible",
                      min_value=0.0, max_value=1000.0),
            "dbc_path": d(self, "dbc_path", "", "DBC file; empty = the bundled biro.dbc"),
            "timeout_factor": d(self, "timeout_factor", 3.0, "a message is stale after this many cycle times",
                                min_value=1.0, max_value=100.0),
            "timeout_min_s": d(self, "timeout_min_s", 0.1, "shortest message timeout, s",
                               min_value=0.01, max_value=60.0),
            "exit_at_end_of_log": d(self, "exit_at_end_of_log", True, "end the process (exit 0) when the log ends"),
            "publish_clock": d(self, "publish_clock", True, "replaying a log: publish /clock from bus time"),
            "start_delay_s": d(self, "start_delay_s", 1.0,
                               "replaying: after activation wait this long (DDS endpoint matching) before "
                               "the first frame", min_value=0.0, max_value=60.0),
            "end_delay_s": d(self, "end_delay_s", 0.5, "replaying: linger this long after the last frame",
                             min_value=0.0, max_value=60.0),
            "resume_file": d(self, "resume_file", "", "replaying: where the replay's position is kept, so a "
                             "restarted bridge resumes it (no frame published twice); '' = start from the "
                             "first frame (biro_can_bridge.resume)"),
            "max_frames_per_poll": d(self, "max_frames_per_poll", 2000, "frames read per poll at most",
                                     min_value=1, max_value=100000),
            "backoff_initial_s": d(self, "backoff_initial_s", 0.1, "first wait before recreating a failed bus, s",
                                   min_value=0.01, max_value=60.0),
            "backoff_max_s": d(self, "backoff_max_s", 5.0, "longest wait between bus re-creations, s",
                               min_value=0.01, max_value=600.0),
            "queue_depth": d(self, "queue_depth", 100, "publisher queue depth (reliable)",
                             min_value=1, max_value=10000),
            # tunable: take effect at once (the next poll, message or diagnostics array)
            "poll_period_s": d(self, "poll_period_s", POLL_PERIOD_S, "bus time read at a time, s: live, how often "
                               "the buses are read; replaying at rate x, every poll_period_s / x of wall time, but "
                               f"at most every {MIN_POLL_WALL_S:g} s", min_value=0.001, max_value=0.1,
                               on_change=self._set_poll_period),
            "diagnostics_period_s": d(self, "diagnostics_period_s", 1.0, "/diagnostics period, s",
                                      min_value=0.1, max_value=60.0,
                                      on_change=lambda v: self.diagnostics.set_period(v)),
            "frame_id": d(self, "frame_id", "base_link", "header frame_id of vehicle messages",
                          on_change=tunable("frame_id")),
            "gnss_frame_id": d(self, "gnss_frame_id", "gnss", "header frame_id of /biro/fix and /biro/gnss",
                               on_change=tunable("gnss_frame_id")),
            "gnss_uere_m": d(self, "gnss_uere_m", 3.0, "GNSS range error for the NavSatFix covariance, m",
                             min_value=0.1, max_value=100.0, on_change=tunable("gnss_uere_m")),
            "battery_design_capacity_ah": d(self, "battery_design_capacity_ah", 111.0,
                                            "pack capacity for BatteryState.design_capacity, Ah",
                                            min_value=1.0, max_value=1000.0,
                                            on_change=tunable("battery_design_capacity_ah")),
        }

    def _set_poll_period(self, period_s: float) -> None:
        self.p["poll_period_s"] = period_s
        if self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = self.create_timer(self._poll_wall_s(), self._poll)

    def _poll_wall_s(self) -> float:
        """The poll timer's period (wall time) for the current parameters."""
        return poll_wall_period(self.p["poll_period_s"], self.p["rate"] if self.replay else 1.0)

    # ---- lifecycle transitions --------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.p
        try:
            try:
                self.codec = Codec(p["dbc_path"] or None)
            except BiroInputError as exc:
                raise ValueError(f"parameter 'dbc_path': {exc}") from exc
            timeouts = default_timeouts(self.codec, factor=p["timeout_factor"], minimum_s=p["timeout_min_s"])
            source = build_source(p["source"], list(p["channels"]), p["log_path"], p["rate"],
                                  p["backoff_initial_s"], p["backoff_max_s"])
            types = _message_types()
        except ValueError as exc:
            self.configure_error = str(exc)
            self.get_logger().error(f"configure failed: {exc}")
            if not p["autostart"]:  # driven by the launcher: a bad configuration ends the process (exit 2)
                print(f"{type(self).__name__}: bad configuration: {exc}", file=sys.stderr, flush=True)
                self.finished, self.exit_code = True, 2
            return TransitionCallbackReturn.FAILURE
        self.types = types
        self.replay = p["source"] == "log"
        self.rx = Receiver(self.codec, source, timeouts=timeouts)
        if self.replay and p["resume_file"]:
            self._resume_from(p["resume_file"], source)
        self.motor = convert.MotorAssembler(side_timeout_s=1.5 * self.codec.messages["MOTOR_L"].cycle_s,
                                            pedal_timeout_s=timeouts.get("PEDALS", 0.1))
        self.last_gnss_stat: Sample | None = None
        qos = QoSProfile(depth=p["queue_depth"], reliability=ReliabilityPolicy.RELIABLE)
        T = types
        # relative names: under `-r __ns:=/car2` they are /car2/biro/...; /clock stays global
        self.pub = {topic: self.create_lifecycle_publisher(T[kind], f"biro/{topic}", qos)
                    for topic, kind in TOPIC_TYPES.items()}
        self.clock_pub = (self.create_lifecycle_publisher(T["Clock"], "/clock", 10)
                          if self.replay and p["publish_clock"] else None)
        if not self.replay:  # open the buses now (a frame read while inactive is dropped, counted)
            self.dropped_inactive += len(self.rx.poll(max_frames=p["max_frames_per_poll"], timeout=0.0))
        self._poll_timer = self.create_timer(self._poll_wall_s(), self._poll)
        self.get_logger().info(
            f"configured: source={p['source']} channels={list(p['channels'])} log_path={p['log_path'] or '-'} "
            f"rate={p['rate']:g} dbc={self.codec.dbc_path}; buses {'open' if _source_up(source) else 'retrying'}")
        return TransitionCallbackReturn.SUCCESS

    def _resume_from(self, path: str, source: LogSource) -> None:
        """Set up the resume file: go on from its point when it is this log's, then keep its promise."""
        rate = self.p["rate"]  # the promise runs 0.5 s of wall time ahead; as fast as possible: a save per read
        self.resume = resume.ResumeWriter(path, self.p["log_path"], resume.HORIZON_S * rate if rate > 0 else 0.0)
        point, why = resume.load(path)
        if point is not None:
            why = point.matches(self.p["log_path"])
        if point is None or why:
            if why != "no resume file":
                self.resumed = f"resume file {path} not used: {why}; replaying from the first frame"
                self.get_logger().warning(self.resumed)
            return
        source.skip_until(point.line, point.promise_raw, resume.JUMP_TOLERANCE_S)
        self.rx.restore_clock(point.last_raw, point.offset, point.bus_time)
        self._last_clock = point.bus_time
        self.resume.resumed_at(point)
        self.resumed = f"resumed the replay at line {point.line} (bus time {point.bus_time:.3f})"
        self.get_logger().info(self.resumed)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        now = time.monotonic()
        if self.replay and self.resumed.startswith("resumed"):
            # the consumers run already, but this is a new DDS participant: what it publishes before their
            # readers have matched its writers goes to nobody (volatile), so wait for them, at most start_delay_s
            self._start_at = now
            self._await_subscribers = (now, now + self.p["start_delay_s"])
        else:
            self._start_at = now + (self.p["start_delay_s"] if self.replay else 0.0)
        self.get_logger().info("active: publishing")
        return super().on_activate(state)

    def _subscribers_awaited(self) -> bool:
        """A resumed replay: True once /biro/motor and /biro/battery each have a subscriber again (or the
        wait is over); logs how long it took."""
        if self._await_subscribers is None:
            return True
        t0, deadline = self._await_subscribers
        now = time.monotonic()
        matched = all(self.pub[t].get_subscription_count() > 0 for t in RESUME_AWAIT_TOPICS)
        if not matched and now < deadline:
            return False
        self._await_subscribers = None
        self.resumed += (f", after {now - t0:.2f} s waiting for subscribers" if matched else
                         f", without subscribers to {'/'.join(RESUME_AWAIT_TOPICS)} after {now - t0:.2f} s")
        self.get_logger().info(self.resumed)
        return True

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._start_at = math.inf
        self.get_logger().info("inactive: not publishing, buses kept open")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        """Close the buses and drop what configure made."""
        if self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = None
        for pub in [*self.pub.values(), *([self.clock_pub] if self.clock_pub is not None else [])]:
            self.destroy_lifecycle_publisher(pub)
        self.pub, self.clock_pub = {}, None
        if self.rx is not None and self.rx.source is not None:
            self.rx.source.close()

    # ---- timers ---------------------------------------------------------------------------------
    def _poll(self) -> None:
        if self.finished or self.rx is None:
            return
        if self.state_label() != "active":
            if not self.replay:  # live: keep the bus drained (no stale backlog on activation), publish nothing
                self.dropped_inactive += len(self.rx.poll(max_frames=self.p["max_frames_per_poll"], timeout=0.0))
            return
        if time.monotonic() < self._start_at or not self._subscribers_awaited():
            return
        if self._end_at is not None:
            if time.monotonic() >= self._end_at:
                self.diagnostics.publish()
                self.finished = True
            return
        samples = self.rx.poll(max_frames=self.p["max_frames_per_poll"], timeout=0.0)
        if self.resume is not None:  # the promise first: a kill after it never publishes a frame twice
            self.resume.before_publish([s.raw_time for s in samples], self.rx.source.line, self.rx)
        for s in samples:
            self._publish(s)
        for ev in self.rx.take_events():
            if ev.kind in ("bus_error", "clock_jump", "log_issue", "timeout", "bus_restart"):
                self.get_logger().warning(f"{ev.kind}: {ev.reason}")
        if self.clock_pub is not None and math.isfinite(self.rx.last_bus_time) \
                and self.rx.last_bus_time != self._last_clock:
            self._last_clock = self.rx.last_bus_time
            self.clock_pub.publish(self.types["Clock"](clock=stamp_msg(self._last_clock)))
        if self.replay and self.rx.finished:
            self.get_logger().info(f"end of log: {self.rx.frames} frames, {self.rx.samples} decoded, "
                                   f"{self.rx.log_issues} log issue(s)")
            if self.resume is not None:  # replayed to its end: the next replay of this log starts afresh
                resume.remove(self.resume.path)
                self.resume = None
            if self.p["exit_at_end_of_log"]:
                self._end_at = time.monotonic() + self.p["end_delay_s"]

    def _header(self, msg: Any, t: float, frame: str) -> Any:
        msg.header.stamp = stamp_msg(t)
        msg.header.frame_id = frame
        return msg

    def _send(self, topic: str, msg: Any) -> None:
        self.pub[topic].publish(msg)
        self.published[topic] = self.published.get(topic, 0) + 1

    def _publish(self, s: Sample) -> None:
        T = self.types
        fid, gfid = self.p["frame_id"], self.p["gnss_frame_id"]
        for t, fields in self.motor.add(s):
            self._send("motor", self._header(T["MotorState"](**fields), t, fid))
        if s.message == "BMS_PACK":
            f = convert.battery_fields(s, self.p["battery_design_capacity_ah"])
            self._send("battery", self._header(T["BatteryState"](**f), s.bus_time, fid))
        elif s.message == "ENV_BME280":
            f = convert.environment_fields(s)
            if math.isfinite(f["pressure_pa"]):
                self._send("pressure", self._header(T["FluidPressure"](fluid_pressure=f["pressure_pa"]),
                                                    s.bus_time, fid))
            if math.isfinite(f["temperature_c"]):
                self._send("ambient_temperature", self._header(T["Temperature"](temperature=f["temperature_c"]),
                                                               s.bus_time, fid))
            if math.isfinite(f["relative_humidity"]):
                self._send("humidity", self._header(
                    T["RelativeHumidity"](relative_humidity=f["relative_humidity"]), s.bus_time, fid))
        elif s.message == "GNSS_STAT":
            self.last_gnss_stat = s
            self._send("gnss", self._header(T["GnssStatus"](**convert.gnss_status_fields(s)), s.bus_time, gfid))
        elif s.message == "GNSS_POS":
            f = convert.navsatfix_fields(s, self.last_gnss_stat, self.p["gnss_uere_m"])
            msg = T["NavSatFix"](latitude=f["latitude"], longitude=f["longitude"], altitude=f["altitude"],
                                 position_covariance=f["position_covariance"],
                                 position_covariance_type=f["position_covariance_type"])
            msg.status.status = f["status"]
            msg.status.service = f["service"]
            self._send("fix", self._header(msg, s.bus_time, gfid))
        elif s.message == "RENTAL":
            self._send("rental", self._header(T["RentalInfo"](**convert.rental_fields(s)), s.bus_time, fid))

    def _diagnostics_stamp(self) -> Any:
        """Replaying: the bus time last put on /clock (None before it: no array stamped 0); live: wall time."""
        if self.replay:
            return stamp_msg(self._last_clock) if math.isfinite(self._last_clock) else None
        return self.get_clock().now().to_msg()

    def _statuses(self) -> list[Any]:
        name = self.get_name()
        state = self.state_label()
        if self.rx is None:
            return [diag.status(f"{name}: bus", diag.WARN, f"{state}: not configured", {"lifecycle_state": state},
                               hardware_id="biro_can")]
        out = []
        for n, level, summary, values in self.rx.diagnostics():
            if n == "bus":
                values = {**values, "lifecycle_state": state, "dropped_inactive": str(self.dropped_inactive)}
                if state != "active":
                    level, summary = max(level, diag.WARN), f"{state}: not publishing ({summary})"
            out.append(diag.status(f"{name}: {n}", level, summary, values, hardware_id="biro_can"))
        return out

    def close(self) -> None:
        """Called by run_node before destruction: save the exact replay position (a clean stop: everything
        read was published), release the buses."""
        if self.resume is not None and self.rx is not None and not self.rx.finished:
            self.resume.write(self.rx.source.line, self.rx.clock_state()[0], self.rx)
        self._release()


TOPIC_TYPES = {"motor": "MotorState", "battery": "BatteryState", "pressure": "FluidPressure",
               "ambient_temperature": "Temperature", "humidity": "RelativeHumidity", "fix": "NavSatFix",
               "gnss": "GnssStatus", "rental": "RentalInfo"}


def _message_types() -> dict[str, Any]:
    """The message classes the bridge publishes (ValueError if biro_interfaces is not built)."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import BatteryState, FluidPressure, NavSatFix, RelativeHumidity, Temperature

    try:
        from biro_interfaces.msg import GnssStatus, MotorState, RentalInfo
    except ImportError as exc:  # the interface package is built by `make setup`
        raise ValueError(f"biro_interfaces is not importable ({exc}): run `make setup`") from exc
    return {"MotorState": MotorState, "GnssStatus": GnssStatus, "RentalInfo": RentalInfo,
            "BatteryState": BatteryState, "FluidPressure": FluidPressure, "NavSatFix": NavSatFix,
            "RelativeHumidity": RelativeHumidity, "Temperature": Temperature, "Clock": Clock}


def _source_up(source: Any) -> bool:
    return bool(getattr(source, "up", True))


def main(argv: list[str] | None = None) -> int:
    return run_node(CanBridgeNode, argv)  # a bad parameter: run_node prints one line and exits 2


if __name__ == "__main__":
    sys.exit(main())
