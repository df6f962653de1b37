"""Receiver: virtual bus, log replay, clock jumps, timeouts, bus failure and back-off, no transmit."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import can
import numpy as np
import pytest
from can_rides import make_ride

from biro_can_bridge.codec import Codec
from biro_can_bridge.receiver import (
    ERROR,
    OK,
    STALE,
    WARN,
    BusSource,
    LogSource,
    ReceiveOnlyBus,
    Receiver,
    TransmitForbidden,
    open_bus,
)
from biro_can_bridge.synthesis import ride_to_messages, write_ride_log


def _frame(codec: Codec, name: str, t: float, **values: float) -> can.Message:
    info = codec.messages[name]
    return can.Message(timestamp=t, arbitration_id=info.frame_id, is_extended_id=False,
                       data=codec.encode(name, values))


def test_virtual_bus_in_one_process() -> None:
    codec = Codec()
    channel = f"biro-test-{os.getpid()}"
    rx = Receiver(codec, BusSource(lambda: open_bus("virtual", channel)))
    rx.poll(timeout=0.0)  # opens the receiving end before anything is sent
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)  # a logger replaying
    try:
        msgs = ride_to_messages(make_ride(2.0), {"crew_mass_kg": "80"}, codec)
        for m in msgs:
            tx.send(m)
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < len(msgs) and time.monotonic() < deadline:
            got.extend(rx.poll(max_frames=500, timeout=0.05))
    finally:
        tx.shutdown()
        rx.source.close()
    assert len(got) == len(msgs)
    for m, s in zip(msgs, got, strict=True):
        assert s.bus_time == pytest.approx(m.timestamp)  # stamped with bus time, not arrival
        assert s.signals == pytest.approx(codec.decode_message(m).signals, nan_ok=True)
    assert all(s.status == "ok" for s in got)
    assert rx.counters["BMS_PACK"].ok == 101 and rx.counters["RENTAL"].ok == 3


def test_log_replay_as_fast_as_possible_and_at_rate(tmp_path: Path) -> None:
    path = tmp_path / "ride.log"
    n = write_ride_log(path, make_ride(2.0), {})
    rx = Receiver(source=LogSource(path, rate=0.0))
    t0 = time.monotonic()
    samples = list(rx)
    assert len(samples) == n and rx.finished and time.monotonic() - t0 < 2.0
    # 2 s of ride at 10x real time: about 0.2 s (bounded, generous for a shared machine)
    rx = Receiver(source=LogSource(path, rate=10.0))
    t0 = time.monotonic()
    samples = list(rx)
    elapsed = time.monotonic() - t0
    assert len(samples) == n
    assert 0.18 <= elapsed < 1.5, elapsed


def test_late_polls_during_fast_replay_raise_no_false_timeouts(tmp_path: Path) -> None:
    path = tmp_path / "ride.log"
    write_ride_log(path, make_ride(2.0), {})
    rx = Receiver(source=LogSource(path, rate=20.0))
    while not rx.finished:
        rx.poll(max_frames=5000, timeout=0.0)
        rx.check_timeouts()
        time.sleep(0.03)  # a busy machine: 30 ms wall between polls = 0.6 s of bus time at 20x
    assert [e for e in rx.take_events() if e.kind == "timeout"] == []
    # once the log has ended, time runs on and every message goes stale
    t_end = time.monotonic() + 0.5
    while rx.state("BMS_PACK") != "stale" and time.monotonic() < t_end:
        time.sleep(0.02)
        rx.check_timeouts()
    assert rx.state("BMS_PACK") == "stale"


def test_replay_reports_corrupt_lines_and_keeps_going(tmp_path: Path) -> None:
    path = tmp_path / "ride.log"
    n = write_ride_log(path, make_ride(2.0), {})
    lines = path.read_text().splitlines()
    lines[50] = "(12.5) can0 XYZ#0011"
    path.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:12])  # and a truncated last line
    rx = Receiver(source=LogSource(path, rate=0.0))
    samples = list(rx)
    events = [e for e in rx.take_events() if e.kind == "log_issue"]
    assert [e.what for e in events] == ["ride.log:51", f"ride.log:{len(lines)}"]
    assert len(samples) == n - 2 and rx.log_issues == 2


def test_clock_jump_backwards_is_reported_and_rebased() -> None:
    codec = Codec()
    rx = Receiver(codec)
    stamps = [100.0 + 0.02 * k for k in range(50)] + [40.0 + 0.02 * k for k in range(50)]
    out = [rx.feed(_frame(codec, "BMS_PACK", t, PackVoltage=48.0, PackCurrent=5.0)) for t in stamps]
    assert all(s is not None and s.signals["PackVoltage"] == pytest.approx(48.0) for s in out)
    bus = [s.bus_time for s in out]
    assert np.all(np.diff(bus) >= 0) and bus[-1] == pytest.approx(100.98 + 0.98)
    assert rx.clock_jumps == 1
    ev = [e for e in rx.take_events() if e.kind == "clock_jump"]
    assert len(ev) == 1 and "jumped back 60.980 s" in ev[0].reason
    # small reordering between the two buses is not a jump
    rx2 = Receiver(codec)
    for t in (1.0, 1.02, 1.015, 1.04):
        rx2.feed(_frame(codec, "BMS_PACK", t, PackVoltage=48.0))
    assert rx2.clock_jumps == 0


def test_signal_that_stops_is_reported_stale_then_recovers() -> None:
    codec = Codec()
    rx = Receiver(codec)
    t = 0.0
    for k in range(50):  # one second of motor + battery at 50 Hz
        t = 0.02 * k
        rx.feed(_frame(codec, "BMS_PACK", t, PackVoltage=48.0))
        rx.feed(_frame(codec, "MOTOR_L", t + 0.001, MotorSpeedL=10.0))
    rx.check_timeouts(t + 0.002)
    assert rx.state("MOTOR_L") == "ok" and rx.state("BMS_PACK") == "ok"
    for k in range(50, 60):  # the left inverter goes silent, the BMS keeps sending
        t = 0.02 * k
        rx.feed(_frame(codec, "BMS_PACK", t, PackVoltage=48.0))
        rx.check_timeouts(t)
    assert rx.state("MOTOR_L") == "stale" and rx.state("BMS_PACK") == "ok"
    ev = [e for e in rx.take_events() if e.kind == "timeout"]
    names = {e.what for e in ev}
    assert "MOTOR_L" in names and "BMS_PACK" not in names
    stale = next(e for e in ev if e.what == "MOTOR_L")
    assert stale.value == "stale" and 0.1 < stale.bus_time - 0.981 <= 0.12  # timeout 100 ms
    # never-seen messages become 'missing' once their own timeout has passed
    assert rx.state("MOTOR_R") == "missing" and rx.state("GNSS_POS") == "waiting"
    diag = {d[0]: d for d in rx.diagnostics(t)}
    assert diag["MOTOR_L"][1] == STALE and diag["BMS_PACK"][1] == OK
    rx.feed(_frame(codec, "MOTOR_L", t + 0.01, MotorSpeedL=10.0))
    rx.check_timeouts(t + 0.011)
    assert rx.state("MOTOR_L") == "ok"
    assert any(e.kind == "recovered" and e.what == "MOTOR_L" for e in rx.take_events())


def test_diagnostics_rates_and_range_warnings() -> None:
    codec = Codec()
    rx = Receiver(codec)
    rx.diagnostics(0.0)
    for k in range(1, 51):
        rx.feed(_frame(codec, "BMS_PACK", 0.02 * k, PackVoltage=48.0))
    bad = bytearray(codec.encode("BMS_PACK", {"PackVoltage": 48.0}))
    bad[0:2] = (100).to_bytes(2, "little")  # 1.00 V: below the 25 V minimum
    rx.feed(can.Message(timestamp=1.01, arbitration_id=0x130, is_extended_id=False, data=bytes(bad)))
    diag = {d[0]: d for d in rx.diagnostics(1.0)}
    name, level, summary, values = diag["BMS_PACK"]
    assert float(values["rate_hz"]) == pytest.approx(51.0, rel=0.03)
    assert level == WARN and "out of range" in summary and values["out_of_range"] == "1"
    assert "PackVoltage=1" in values["last_problem"]


class FlakyBus:
    """A bus that delivers `frames` then fails its receive; counts send calls (must stay 0)."""

    sends = 0

    def __init__(self, frames: list[can.Message]) -> None:
        self.frames = list(frames)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.frames:
            return self.frames.pop(0)
        raise can.CanOperationError("device went away")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        FlakyBus.sends += 1
        raise AssertionError("the receiver must never transmit")

    def shutdown(self) -> None:
        pass


def test_bus_failure_recreated_with_exponential_backoff() -> None:
    codec = Codec()
    now = [0.0]
    opened: list[float] = []
    fail_opens = [2]  # the first two re-opens fail too (device still absent)

    def factory() -> ReceiveOnlyBus:
        opened.append(now[0])
        if len(opened) > 1 and fail_opens[0] > 0:
            fail_opens[0] -= 1
            raise OSError("No such device")
        return ReceiveOnlyBus(FlakyBus([_frame(codec, "BMS_PACK", now[0], PackVoltage=48.0)] * 3))

    src = BusSource(factory, "can0", backoff_s=0.1, backoff_max_s=0.4, clock=lambda: now[0])
    rx = Receiver(codec, src, clock=lambda: now[0])
    got = 0
    for _ in range(200):  # 2 s of fake time in 10 ms polls
        got += len(rx.poll(timeout=0.0))
        now[0] = round(now[0] + 0.01, 6)
    # open at 0 -> 3 frames -> recv error -> retry after 0.1 (fails), 0.2 (fails), 0.4 (ok)
    assert opened[:4] == pytest.approx([0.0, 0.1, 0.3, 0.7], abs=0.0101)  # polled every 10 ms
    # after a good frame the back-off starts again at 0.1; it never exceeds 0.4
    gaps = np.diff(opened)
    assert np.all(gaps <= 0.4 + 1e-9) and gaps[3] == pytest.approx(0.1, abs=0.0101)
    assert src.restarts >= 2 and src.errors >= 4 and got == 3 * (src.restarts + 1)
    kinds = [e.kind for e in rx.take_events()]
    assert "bus_error" in kinds and "bus_restart" in kinds
    assert FlakyBus.sends == 0
    bus_diag = rx.diagnostics(now[0])[-1]
    assert bus_diag[0] == "bus" and int(bus_diag[3]["bus_restarts"]) == src.restarts


def test_bus_that_never_opens_is_reported_down() -> None:
    now = [0.0]

    def factory() -> ReceiveOnlyBus:
        raise OSError("[Errno 19] No such device: can0")

    src = BusSource(factory, "can0", backoff_s=0.1, backoff_max_s=1.0, clock=lambda: now[0])
    rx = Receiver(source=src, clock=lambda: now[0])
    for _ in range(100):
        rx.poll()
        now[0] += 0.05
    assert 5 <= src.errors <= 10  # 0.1, 0.2, 0.4, 0.8, then every 1 s over 5 s
    name, level, summary, values = rx.diagnostics(now[0])[-1]
    assert level == 2 and "bus down" in summary and "No such device" in values["last_bus_error"]


def test_receive_only_wrapper_refuses_to_send() -> None:
    bus = ReceiveOnlyBus(can.Bus(interface="virtual", channel=f"biro-tx-{os.getpid()}"))
    try:
        with pytest.raises(TransmitForbidden):
            bus.send(can.Message(arbitration_id=0x110, data=b"\x00" * 8))
    finally:
        bus.shutdown()


def test_nan_timestamp_is_stamped_not_dropped() -> None:
    codec = Codec()
    rx = Receiver(codec)
    rx.feed(_frame(codec, "BMS_PACK", 5.0, PackVoltage=48.0))
    s = rx.feed(_frame(codec, "BMS_PACK", math.nan, PackVoltage=47.0))
    assert s is not None and s.bus_time == 5.0 and s.signals["PackVoltage"] == pytest.approx(47.0)
    assert rx.bad_timestamps == 1


def _error_frame(t: float, cls: int, ctrl: int = 0) -> can.Message:
    """A SocketCAN error frame: class bits in the id, controller detail in data[1]."""
    return can.Message(timestamp=t, arbitration_id=cls, is_error_frame=True, is_extended_id=False,
                       data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0]))


def test_error_frames_and_bus_off_are_counted_and_the_bus_recreated() -> None:
    """Noise (protocol/bus errors), the controller going error-passive, then bus-off: each counted
    by class, bus-off is ERROR on /diagnostics and the bus is recreated with back-off; frames
    after it bring the bus back to active."""
    codec = Codec()
    now = [0.0]
    script: list[list[can.Message]] = [[
        _frame(codec, "BMS_PACK", 0.0, PackVoltage=48.0),
        _error_frame(0.01, 0x008 | 0x080),  # protocol violation + bus error (noise)
        _error_frame(0.02, 0x004, 0x20),  # controller: RX error-passive
        _error_frame(0.03, 0x040),  # bus-off
    ], [_error_frame(0.5, 0x100), _frame(codec, "BMS_PACK", 0.52, PackVoltage=48.5)]]
    opened: list[float] = []

    class ScriptedBus(can.BusABC):
        """A python-can Bus replaying a script, then silent; it refuses to send (the bridge never does)."""

        def __init__(self, frames: list[can.Message]) -> None:
            self.frames = list(frames)
            super().__init__(channel="can0")

        def _recv_internal(self, timeout):
            return (self.frames.pop(0) if self.frames else None), False

        def send(self, msg, timeout=None):
            raise AssertionError("the receiver must never transmit")

    def factory() -> ReceiveOnlyBus:
        opened.append(now[0])
        return ReceiveOnlyBus(ScriptedBus(script.pop(0) if script else []))

    src = BusSource(factory, "can0", backoff_s=0.2, backoff_max_s=1.0, clock=lambda: now[0])
    rx = Receiver(codec, src, clock=lambda: now[0])
    rx.poll(timeout=0.0)
    assert rx.bus_state == "bus_off" and not src.up
    assert dict(rx.error_kinds) == {"protocol": 1, "bus_error": 1, "controller": 1, "bus_off": 1}
    name, level, summary, values = rx.diagnostics(now[0])[-1]
    assert level == ERROR and "bus down" in summary and "bus-off" in values["last_bus_error"]
    for _ in range(30):  # 0.3 s in 10 ms polls: reopened once, after the 0.2 s back-off
        now[0] = round(now[0] + 0.01, 6)
        rx.poll(timeout=0.0)
    assert opened == pytest.approx([0.0, 0.2], abs=0.0101) and src.restarts == 1
    assert rx.bus_state == "active"  # the kernel's "restarted" error frame, then frames again
    kinds = [e.kind for e in rx.take_events()]
    assert kinds.count("error_frame") >= 3 and "bus_restart" in kinds
    name, level, summary, values = rx.diagnostics(now[0])[-1]
    assert level != ERROR and values["controller_state"] == "active" and "bus_off=1" in values["error_classes"]


def test_the_bridge_has_no_transmit_path() -> None:
    """No code of the bridge calls send / send_periodic on anything (the wrapper refusing it is the
    second line): parsed, so a new call anywhere in the package fails this test."""
    import ast

    import biro_can_bridge

    pkg = Path(biro_can_bridge.__file__).parent
    calls = []
    for f in sorted(pkg.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in (
                    "send", "send_periodic"):
                calls.append(f"{f.name}:{node.lineno}")
    assert calls == [], f"transmit calls in the bridge: {calls}"


def test_socketcan_on_vcan_receives_and_never_sends() -> None:
    """Where the kernel has vcan (the car's Linux, a CI host with it): the real SocketCAN path."""
    import shutil
    import subprocess

    name = f"vbiro{os.getpid() % 1000}"
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command")
    r = subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"no vcan here (SocketCAN is not available on this machine: {r.stderr.strip()})")
    try:
        subprocess.run(["ip", "link", "set", "up", name], check=True)
        codec = Codec()
        rx = Receiver(codec, BusSource(lambda: open_bus("socketcan", name), name))
        rx.poll(timeout=0.0)
        tx = can.Bus(interface="socketcan", channel=name)
        try:
            tx.send(_frame(codec, "BMS_PACK", 0.0, PackVoltage=48.0))
            got = []
            for _ in range(50):
                got += rx.poll(timeout=0.02)
                if got:
                    break
        finally:
            tx.shutdown()
        assert got and got[0].signals["PackVoltage"] == pytest.approx(48.0)
        with pytest.raises(TransmitForbidden):
            rx.source.bus.send(_frame(codec, "BMS_PACK", 0.0, PackVoltage=1.0))
        rx.source.close()
    finally:
        subprocess.run(["ip", "link", "del", name], capture_output=True)
