"""The CAN receiver (pure, no ROS): frames in, decoded and range-checked samples out.

Modelled on ros2_socketcan's receiver and python-can's single Bus abstraction: every source
(SocketCAN channels, python-can virtual / udp_multicast buses, candump/asc/blf log replay) is
read through `recv(timeout)`. The receiver

- decodes with the DBC and range-checks (codec.Codec),
- stamps each sample with bus time (the frame's own timestamp), re-based after a clock jump
  backwards so stamps keep increasing (the jump is reported),
- tracks each message's timeout (ok / stale / missing),
- supervises live buses: a receive error closes the bus and it is recreated with exponential
  back-off, counted and reported (python-can buses do not heal by themselves, and its Notifier
  thread dies on an error: so no Notifier here, the caller polls),
- never transmits: buses are wrapped receive-only (`ReceiveOnlyBus.send` raises), and nothing
  here calls send.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import can

from biro_can_bridge.codec import Codec
from biro_can_bridge.logs import LogFrames
from biro_can_bridge.timeouts import TimeoutTracker, default_timeouts

# diagnostic_msgs/DiagnosticStatus levels, repeated here so the core needs no ROS
OK, WARN, ERROR, STALE = 0, 1, 2, 3

# SocketCAN error frames (linux/can/error.h): the class bits of the id, the controller detail in data[1]
CAN_ERR_CLASSES = {0x001: "tx_timeout", 0x002: "lost_arbitration", 0x004: "controller", 0x008: "protocol",
                   0x010: "transceiver", 0x020: "no_ack", 0x040: "bus_off", 0x080: "bus_error", 0x100: "restarted"}
CAN_ERR_CRTL_WARNING, CAN_ERR_CRTL_PASSIVE, CAN_ERR_CRTL_ACTIVE = 0x0C, 0x30, 0x40


def error_classes(msg: can.Message) -> list[str]:
    """The error classes a SocketCAN error frame carries (empty: a generic error frame)."""
    return [name for bit, name in CAN_ERR_CLASSES.items() if int(msg.arbitration_id) & bit]


class TransmitForbidden(RuntimeError):
    """Raised by any attempt to send on a vehicle bus through the bridge."""


@dataclass
class Sample:
    """One decoded frame: physical signals in DBC units (NaN = not available or rejected).

    bus_time: the frame's timestamp, re-based after clock jumps (s); raw_time: as received.
    status: 'ok' or 'out_of_range' (then `problems` names the rejected signals).
    """

    message: str
    bus_time: float
    raw_time: float
    signals: dict[str, float]
    status: str = "ok"
    channel: Any = None
    problems: list[str] = field(default_factory=list)


@dataclass
class Event:
    """Something to report: kind is bad_dlc, unknown_id, out_of_range, error_frame,
    remote_frame, clock_jump, clock_gap, bad_timestamp, bus_error, bus_restart, log_issue,
    timeout (message went stale/missing) or recovered."""

    kind: str
    what: str
    value: str
    reason: str
    bus_time: float = math.nan
    frame_id: int | None = None


class FrameSource(Protocol):
    """What the receiver reads from. `recv` returns one frame or None; it never raises."""

    rate: float  # bus seconds per wall second (1 live, x for replay, 0 as fast as possible)
    finished: bool  # a log has been read to its end

    def recv(self, timeout: float) -> can.Message | None: ...

    def take_events(self) -> list[Event]: ...

    def close(self) -> None: ...


class ReceiveOnlyBus:
    """A python-can Bus without transmit: `send` raises TransmitForbidden, always."""

    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus
        self.channel_info = getattr(bus, "channel_info", "")

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._bus.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        raise TransmitForbidden("biro_can_bridge never transmits on the vehicle bus")

    def shutdown(self) -> None:
        self._bus.shutdown()


def open_bus(interface: str, channel: str, **kwargs: Any) -> ReceiveOnlyBus:
    """Open a python-can bus for listening only (own messages not received back).

    SocketCAN has no listen-only switch in python-can (that is `ip link set canX type can
    listen-only on` on the host); the wrapper guarantees nothing is sent from here.
    """
    kw: dict[str, Any] = {"receive_own_messages": False}
    kw.update(kwargs)
    return ReceiveOnlyBus(can.Bus(interface=interface, channel=channel, **kw))


class BusSource:
    """A supervised live bus: a receive error closes it and it is recreated after a back-off
    that doubles from `backoff_s` up to `backoff_max_s` (reset by the first frame received)."""

    def __init__(
        self,
        factory: Callable[[], Any],
        name: str = "bus",
        backoff_s: float = 0.1,
        backoff_max_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.factory = factory
        self.name = name
        self.rate = 1.0
        self.finished = False
        self.backoff_initial = backoff_s
        self.backoff_max = backoff_max_s
        self.backoff = backoff_s
        self.clock = clock
        self.bus: Any = None
        self.next_attempt = clock()
        self.errors = 0
        self.restarts = 0
        self.opened = 0
        self.last_error = ""
        self._events: list[Event] = []

    @property
    def up(self) -> bool:
        return self.bus is not None

    def _fail(self, what: str, exc: BaseException) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        self._events.append(Event("bus_error", self.name, what, f"{self.name}: {what} failed: {self.last_error}; "
                                  f"retry in {self.backoff:.2g} s"))
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001 - a broken bus may fail to close too
                pass
        self.bus = None
        self.next_attempt = self.clock() + self.backoff
        self.backoff = min(2.0 * self.backoff, self.backoff_max)

    def _ensure(self) -> bool:
        if self.bus is not None:
            return True
        if self.clock() < self.next_attempt:
            return False
        try:
            self.bus = self.factory()
        except Exception as exc:  # noqa: BLE001 - interfaces raise OSError, CanError, ValueError...
            self._fail("open", exc)
            return False
        self.opened += 1
        if self.opened > 1:
            self.restarts += 1
            self._events.append(Event("bus_restart", self.name, str(self.restarts), f"{self.name}: bus recreated"))
        return True

    def restart(self, reason: str) -> None:
        """Close the bus and open it again after the back-off (bus-off: the controller left the
        bus; with `restart-ms` the kernel brings it back, a new socket then reads it again)."""
        self._fail("bus", RuntimeError(reason))

    def recv(self, timeout: float) -> can.Message | None:
        if not self._ensure():
            if timeout > 0:
                time.sleep(min(timeout, max(0.0, self.next_attempt - self.clock())))
            return None
        try:
            msg = self.bus.recv(timeout)
        except Exception as exc:  # noqa: BLE001 - any receive error means: recreate the bus
            self._fail("recv", exc)
            return None
        if msg is not None:
            self.backoff = self.backoff_initial
        return msg

    def take_events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    def close(self) -> None:
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001
                pass
            self.bus = None


class MultiSource:
    """Several live sources (e.g. can0 = CAN_Motor, can1 = CAN_Comfort) read in turn."""

    def __init__(self, sources: Sequence[BusSource]) -> None:
        self.sources = list(sources)
        self.rate = 1.0
        self.finished = False
        self._next = 0

    def recv(self, timeout: float) -> can.Message | None:
        deadline = time.monotonic() + timeout
        while True:
            for _ in range(len(self.sources)):
                src = self.sources[self._next]
                self._next = (self._next + 1) % len(self.sources)
                msg = src.recv(0.0)
                if msg is not None:
                    return msg
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            time.sleep(min(left, 0.002))

    def take_events(self) -> list[Event]:
        out: list[Event] = []
        for s in self.sources:
            out.extend(s.take_events())
        return out

    @property
    def errors(self) -> int:
        return sum(s.errors for s in self.sources)

    @property
    def restarts(self) -> int:
        return sum(s.restarts for s in self.sources)

    @property
    def up(self) -> bool:
        return all(s.up for s in self.sources)

    def close(self) -> None:
        for s in self.sources:
            s.close()


class LogSource:
    """Replay a candump .log / .asc / .blf: `rate` x real time (0 = as fast as possible).

    Pacing follows the frames' own clock; a jump backwards costs no waiting and a gap forward
    is waited (scaled by rate). Bad lines are reported as log_issue events with their line
    number; the frames around them are kept.
    """

    def __init__(self, path: str | Path, rate: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not (rate >= 0 and math.isfinite(rate)):
            raise ValueError(f"replay rate must be >= 0, got {rate}")
        self.frames = LogFrames(path)
        self.rate = rate
        self.clock = clock
        self.finished = False
        self._it: Iterator[tuple[int, can.Message]] = iter(self.frames)
        self._pending: tuple[int, can.Message] | None = None
        self._prev_ts: float | None = None
        self._play_t = 0.0  # bus seconds played so far
        self._wall0: float | None = None
        self._issues_seen = 0
        self.line = 0
        self._skip: tuple[int, float, float] | None = None  # resume: (line, promise raw time, jump tolerance)
        self._resumed_line = -1
        self.skipped = 0

    def skip_until(self, line: int, promise_raw: float, jump_tolerance_s: float = 0.05) -> None:
        """Resume a replay (biro_can_bridge.resume): the frames up to `line`, then those after it up to the
        raw time `promise_raw` (until the log's clock jumps back), are read without pacing and dropped."""
        self._skip = (line, promise_raw, jump_tolerance_s)
        self._resumed_line = line

    def _skip_frames(self) -> None:
        line_max, promise, tol = self._skip  # type: ignore[misc]
        prev = -math.inf
        while True:
            item = self._peek()
            if item is None:
                break
            line, msg = item
            ts = msg.timestamp
            if line > line_max and not (math.isfinite(ts) and prev - tol <= ts <= promise):
                break
            if math.isfinite(ts):
                prev = ts
            self._pending = None
            self.line = line
            self.skipped += 1
        self._skip = None

    def _peek(self) -> tuple[int, can.Message] | None:
        if self._pending is None and not self.finished:
            try:
                self._pending = next(self._it)
            except StopIteration:
                self.finished = True
        return self._pending

    def recv(self, timeout: float) -> can.Message | None:
        if self._skip is not None:
            self._skip_frames()
        item = self._peek()
        if item is None:
            return None
        line, msg = item
        ts = msg.timestamp
        if self.rate > 0:
            if self._wall0 is None:
                self._wall0 = self.clock()
            step = 0.0 if self._prev_ts is None or not math.isfinite(ts) else max(0.0, ts - self._prev_ts)
            due = self._wall0 + (self._play_t + step) / self.rate
            now = self.clock()
            if now < due:
                if timeout <= 0:
                    return None
                time.sleep(min(timeout, due - now))
                if self.clock() < due:
                    return None
            self._play_t += step
        if math.isfinite(ts):
            self._prev_ts = ts  # after a jump back, pacing continues from the new clock
        self._pending = None
        self.line = line
        return msg

    def take_events(self) -> list[Event]:
        new = self.frames.issues[self._issues_seen :]
        self._issues_seen = len(self.frames.issues)
        # a resumed replay: the issues of the lines it skipped were reported by the process before
        return [Event("log_issue", f"{self.frames.path.name}:{i.line}", i.value, i.reason) for i in new
                if i.line > self._resumed_line]

    def close(self) -> None:
        self.finished = True


class MessageCounters:
    """Per-message counters and the state shown in /diagnostics."""

    def __init__(self) -> None:
        self.frames = 0
        self.ok = 0
        self.out_of_range = 0
        self.bad_dlc = 0
        self.last_problem = ""
        self.window_frames = 0  # since the last diagnostics() call
        self.window_range = 0
        self.window_dlc = 0


class Receiver:
    """Decode, range-check, stamp, time out. Feed it frames (`feed`) or give it a source (`poll`)."""

    def __init__(
        self,
        codec: Codec | None = None,
        source: FrameSource | None = None,
        timeouts: dict[str, float] | None = None,
        jump_tolerance_s: float = 0.05,
        gap_report_s: float = 5.0,
        max_events: int = 1000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.codec = codec or Codec()
        self.source = source
        self.timeouts = dict(default_timeouts(self.codec))
        if timeouts:
            unknown = set(timeouts) - set(self.codec.messages)
            if unknown:
                raise ValueError(f"timeouts for messages not in the DBC: {', '.join(sorted(unknown))}")
            self.timeouts.update(timeouts)
        self.tracker = TimeoutTracker(self.timeouts)
        self.jump_tolerance = jump_tolerance_s
        self.gap_report = gap_report_s
        self.clock = clock
        self.events: collections.deque[Event] = collections.deque(maxlen=max_events)
        self.counters = {name: MessageCounters() for name in self.codec.messages}
        self.unknown_ids: collections.Counter[int] = collections.Counter()
        self.unknown_frames = 0
        self.error_frames = 0
        self.error_kinds: collections.Counter[str] = collections.Counter()  # per SocketCAN error class
        self.bus_state = "active"  # active | warning | passive | bus_off (from the error frames)
        self.remote_frames = 0
        self.clock_jumps = 0
        self.clock_gaps = 0
        self.bad_timestamps = 0
        self.log_issues = 0
        self.frames = 0
        self.samples = 0
        self.first_bus_time = math.nan
        self.last_bus_time = math.nan
        self._last_raw: float | None = None
        self._offset = 0.0
        self._wall_at_last = clock()
        self._diag_bus_time = math.nan

    # ---- the bus clock ---------------------------------------------------------------------------
    def clock_state(self) -> tuple[float, float]:
        """(last raw frame time, offset of the clock jumps so far): what a resumed replay goes on from."""
        return (self._last_raw if self._last_raw is not None else math.nan), self._offset

    def restore_clock(self, last_raw: float, offset: float, bus_time: float) -> None:
        """Go on from a saved clock (a resumed replay): stamps continue, re-based as they were."""
        if math.isfinite(last_raw):
            self._last_raw = last_raw
        self._offset = offset
        if math.isfinite(bus_time) and bus_time > 0:
            self.last_bus_time = bus_time

    # ---- one frame ---------------------------------------------------------------------------
    def _stamp(self, raw: float) -> float:
        if not math.isfinite(raw):
            self.bad_timestamps += 1
            t = self.last_bus_time if math.isfinite(self.last_bus_time) else 0.0
            self._event("bad_timestamp", "timestamp", repr(raw), "frame timestamp not finite, stamped with "
                        "the previous bus time", t)
            return t
        if self._last_raw is None:
            self._last_raw = raw
            return raw
        if raw < self._last_raw - self.jump_tolerance:
            # clock jumped backwards: continue from the last bus time, keep going
            self.clock_jumps += 1
            new_offset = self.last_bus_time - raw
            self._event("clock_jump", "timestamp", f"{raw:.6f}",
                        f"bus clock jumped back {self._last_raw - raw:.3f} s; re-based", self.last_bus_time)
            self._offset = new_offset
            self._last_raw = raw
            return raw + self._offset
        if raw - self._last_raw > self.gap_report:
            self.clock_gaps += 1
            self._event("clock_gap", "timestamp", f"{raw:.6f}",
                        f"no frame for {raw - self._last_raw:.3f} s", raw + self._offset)
        self._last_raw = max(self._last_raw, raw)
        return raw + self._offset

    def _error_frame(self, msg: can.Message, t: float) -> None:
        """Count an error frame by class, follow the controller state, and on bus-off recreate the
        bus (with back-off) and say so."""
        self.error_frames += 1
        kinds = error_classes(msg) or ["error_frame"]
        self.error_kinds.update(kinds)
        data = bytes(msg.data or b"")
        ctrl = data[1] if len(data) > 1 else 0
        old = self.bus_state
        if "bus_off" in kinds:
            self.bus_state = "bus_off"
        elif "restarted" in kinds or "controller" in kinds and ctrl & CAN_ERR_CRTL_ACTIVE:
            self.bus_state = "active"
        elif "controller" in kinds and ctrl & CAN_ERR_CRTL_PASSIVE:
            self.bus_state = "passive"
        elif "controller" in kinds and ctrl & CAN_ERR_CRTL_WARNING:
            self.bus_state = "warning"
        if self.bus_state != old or self.error_kinds[kinds[0]] == 1:
            self._event("error_frame", "bus", ",".join(kinds),
                        f"CAN error frame ({', '.join(kinds)}); controller {old} -> {self.bus_state}", t)
        if self.bus_state == "bus_off" and old != "bus_off":
            restart = getattr(self.source, "restart", None)
            if callable(restart):
                restart("bus-off (error frame): recreating the bus")
            elif isinstance(self.source, MultiSource):  # the bus the frame came from (all if unknown)
                mine = [src for src in self.source.sources if src.name == msg.channel] or self.source.sources
                for src in mine:
                    src.restart("bus-off (error frame): recreating the bus")

    def _event(self, kind: str, what: str, value: str, reason: str, t: float = math.nan,
               frame_id: int | None = None) -> None:
        self.events.append(Event(kind, what, value, reason, t, frame_id))

    def feed(self, msg: can.Message) -> Sample | None:
        """Process one frame; returns a Sample for a decodable DBC frame, else None. Never raises."""
        self.frames += 1
        try:
            raw_t = float(msg.timestamp)
        except (TypeError, ValueError):
            raw_t = math.nan
        t = self._stamp(raw_t)
        if math.isnan(self.first_bus_time):
            self.first_bus_time = t
        if not math.isfinite(self.last_bus_time) or t > self.last_bus_time:
            self.last_bus_time = t
        self._wall_at_last = self.clock()
        try:
            dec = self.codec.decode_message(msg)
        except Exception as exc:  # noqa: BLE001 - belt and braces: a frame must never stop us
            self._event("bad_frame", f"0x{msg.arbitration_id:X}", bytes(msg.data or b"").hex(),
                        f"decode failed: {exc}", t, msg.arbitration_id)
            return None
        if dec.status == "unknown_id":
            self.unknown_frames += 1
            self.unknown_ids[msg.arbitration_id] += 1
            if self.unknown_ids[msg.arbitration_id] == 1:
                self._event("unknown_id", "frame", f"0x{msg.arbitration_id:X}", dec.problems[0], t,
                            msg.arbitration_id)
            return None
        if dec.status == "error_frame":
            self._error_frame(msg, t)
            return None
        if self.bus_state == "bus_off":  # frames again: the controller is back on the bus
            self.bus_state = "active"
            self._event("recovered", "bus", "active", "frames received again after bus-off", t)
        if dec.status == "remote_frame":
            self.remote_frames += 1
            return None
        c = self.counters[dec.message]
        c.frames += 1
        c.window_frames += 1
        if dec.status == "bad_dlc":
            c.bad_dlc += 1
            c.window_dlc += 1
            c.last_problem = dec.problems[0]
            self._event("bad_dlc", dec.message, bytes(msg.data or b"").hex(), dec.problems[0], t,
                        msg.arbitration_id)
            return None
        self.tracker.seen(dec.message, t)
        if dec.status == "out_of_range":
            c.out_of_range += 1
            c.window_range += 1
            c.last_problem = "; ".join(dec.problems)
            for p in dec.problems:
                name, _, rest = p.partition("=")
                self._event("out_of_range", name, rest.split(" ")[0], f"{dec.message}: {p}", t,
                            msg.arbitration_id)
        else:
            c.ok += 1
        self.samples += 1
        return Sample(dec.message, t, raw_t, dec.signals, dec.status, msg.channel, dec.problems)

    # ---- from a source ---------------------------------------------------------------------------
    def poll(self, max_frames: int = 1000, timeout: float = 0.0) -> list[Sample]:
        """Read up to max_frames frames now (waiting at most `timeout` for the first)."""
        if self.source is None:
            raise RuntimeError("Receiver.poll needs a source")
        out: list[Sample] = []
        wait = timeout
        for _ in range(max_frames):
            msg = self.source.recv(wait)
            wait = 0.0
            self._source_events()
            if msg is None:
                break
            s = self.feed(msg)
            if s is not None:
                out.append(s)
        self._source_events()
        return out

    def _source_events(self) -> None:
        if self.source is None:
            return
        for ev in self.source.take_events():
            if ev.kind == "log_issue":
                self.log_issues += 1
            self.events.append(ev)

    def __iter__(self) -> Iterator[Sample]:
        """Samples until the source is finished (for log replay)."""
        while self.source is not None and not self.source.finished:
            yield from self.poll(max_frames=1000, timeout=0.05)

    @property
    def finished(self) -> bool:
        return self.source is not None and self.source.finished

    def take_events(self) -> list[Event]:
        out = list(self.events)
        self.events.clear()
        return out

    # ---- time and state ----------------------------------------------------------------------------
    def bus_now(self) -> float:
        """Estimated bus time now. Live: the last frame's stamp plus the wall time since (a bus
        gone silent times out). Replaying: the last stamp itself while the log plays, so a slow
        or late poll never makes a message look stale (only the log's own frames count); after
        the end of the log the clock runs on at the replay rate (at least real time)."""
        if not math.isfinite(self.last_bus_time):
            return math.nan
        src = self.source
        if src is None:
            return self.last_bus_time
        if isinstance(src, LogSource):
            if not src.finished:
                return self.last_bus_time
            rate = max(src.rate, 1.0)
        else:
            rate = getattr(src, "rate", 1.0)
        return self.last_bus_time + rate * max(0.0, self.clock() - self._wall_at_last)

    def check_timeouts(self, now: float | None = None) -> list[tuple[str, str, str]]:
        """Update ok/stale/missing per message at bus time `now` (default bus_now()); report changes."""
        t = self.bus_now() if now is None else now
        if not math.isfinite(t):
            return []
        changes = self.tracker.update(t)
        for name, old, new in changes:
            if new in ("stale", "missing"):
                age = self.tracker.age(name, t)
                how = "never received" if new == "missing" else f"last frame {age:.3f} s ago"
                self._event("timeout", name, new, f"{name} {new}: {how} (timeout {self.timeouts[name]:g} s)", t)
            elif old in ("stale", "missing") and new == "ok":
                self._event("recovered", name, new, f"{name} received again", t)
        return changes

    def state(self, message: str) -> str:
        """ok / stale / missing / waiting from the timeout tracker (call check_timeouts first)."""
        return self.tracker.state.get(message, "untracked")

    def diagnostics(self, now: float | None = None) -> list[tuple[str, int, str, dict[str, str]]]:
        """(name, level, summary, key/values) per message and one for the bus: the content of
        /diagnostics. Rates are frames per bus second since the previous call."""
        t = self.bus_now() if now is None else now
        self.check_timeouts(t)
        dt = t - self._diag_bus_time if math.isfinite(self._diag_bus_time) and math.isfinite(t) else math.nan
        out: list[tuple[str, int, str, dict[str, str]]] = []
        for name, c in self.counters.items():
            st = self.state(name)
            rate = c.window_frames / dt if dt and dt > 0 else math.nan
            expected = self.codec.messages[name].cycle_s
            level, summary = OK, "ok"
            if st in ("stale", "missing"):
                level, summary = STALE, st
            elif c.window_dlc:
                level, summary = WARN, f"{c.window_dlc} frame(s) with a wrong DLC"
            elif c.window_range:
                level, summary = WARN, f"{c.window_range} frame(s) with values out of range"
            elif st == "waiting":
                summary = "waiting for the first frame"
            values = {
                "state": st,
                "rate_hz": f"{rate:.2f}",
                "expected_rate_hz": f"{1.0 / expected:.2f}" if expected else "",
                "age_s": f"{self.tracker.age(name, t):.3f}" if math.isfinite(t) else "inf",
                "timeout_s": f"{self.timeouts.get(name, math.inf):g}",
                "frames": str(c.frames),
                "out_of_range": str(c.out_of_range),
                "bad_dlc": str(c.bad_dlc),
                "last_problem": c.last_problem,
            }
            out.append((name, level, summary, values))
            c.window_frames = c.window_range = c.window_dlc = 0
        src = self.source
        restarts = int(getattr(src, "restarts", 0))
        errors = int(getattr(src, "errors", 0))
        up = bool(getattr(src, "up", True))
        level, summary = OK, "receiving"
        if not up:
            level, summary = ERROR, f"bus down, recreating ({errors} error(s))"
        elif self.bus_state == "bus_off":
            level, summary = ERROR, "bus off: the CAN controller left the bus; recreating the bus"
        elif self.bus_state in ("warning", "passive"):
            level, summary = WARN, f"CAN controller error-{self.bus_state}"
        elif self.clock_jumps or restarts or self.log_issues or self.unknown_frames:
            level, summary = WARN, "receiving with problems (see values)"
        if self.frames == 0:
            summary = "no frames yet" if up else summary
        out.append(("bus", level, summary, {
            "frames": str(self.frames),
            "samples": str(self.samples),
            "unknown_id_frames": str(self.unknown_frames),
            "unknown_ids": " ".join(f"0x{i:X}" for i, _ in self.unknown_ids.most_common(10)),
            "error_frames": str(self.error_frames),
            "error_classes": " ".join(f"{k}={v}" for k, v in sorted(self.error_kinds.items())),
            "controller_state": self.bus_state,
            "bus_errors": str(errors),
            "bus_restarts": str(restarts),
            "last_bus_error": str(getattr(src, "last_error", "")),
            "clock_jumps": str(self.clock_jumps),
            "clock_gaps": str(self.clock_gaps),
            "log_issues": str(self.log_issues),
            "bus_time": f"{self.last_bus_time:.6f}",
        }))
        self._diag_bus_time = t
        return out
