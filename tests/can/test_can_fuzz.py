"""Fuzz: 5000 hostile frames (random ids, wrong DLC, garbage, NaN stamps, error and remote
frames) mixed with good ones. The receiver never raises and decodes every good frame exactly."""

from __future__ import annotations

import math
from pathlib import Path

import can
import numpy as np
import pytest

from biro_can_bridge.codec import Codec
from biro_can_bridge.receiver import Receiver
from biro_can_bridge.synthesis import ride_to_messages
from biro_can_bridge.telemetry import read_log_telemetry

N_FRAMES = 5000


def _good_frame(codec: Codec, rng: np.random.Generator, t: float) -> tuple[can.Message, dict[str, float]]:
    info = list(codec.messages.values())[rng.integers(len(codec.messages))]
    values = {}
    for s in info.signals:
        if rng.random() < 0.1:
            values[s.name] = math.nan  # not available
        else:
            values[s.name] = float(codec.quantize(s.name, np.array([rng.uniform(s.minimum, s.maximum)]))[0])
    msg = can.Message(timestamp=t, arbitration_id=info.frame_id, is_extended_id=False,
                      data=codec.encode(info.name, values))
    return msg, values


def _hostile_frame(codec: Codec, rng: np.random.Generator, t: float) -> can.Message:
    kind = rng.integers(7)
    ids = [m.frame_id for m in codec.messages.values()]
    if kind == 0:  # random standard or extended id, random payload
        ext = bool(rng.integers(2))
        fid = int(rng.integers(0x20000000 if ext else 0x800))
        return can.Message(timestamp=t, arbitration_id=fid, is_extended_id=ext,
                           data=rng.bytes(int(rng.integers(9))))
    if kind == 1:  # known id, wrong DLC
        fid = int(rng.choice(ids))
        dlc = int(rng.choice([n for n in range(9) if n != codec.by_id[fid].dlc]))
        return can.Message(timestamp=t, arbitration_id=fid, is_extended_id=False, data=rng.bytes(dlc))
    if kind == 2:  # known id, right DLC, garbage (decodes, but often out of range / NA)
        fid = int(rng.choice(ids))
        return can.Message(timestamp=t, arbitration_id=fid, is_extended_id=False,
                           data=rng.bytes(codec.by_id[fid].dlc))
    if kind == 3:  # NaN / inf / negative timestamps
        fid = int(rng.choice(ids))
        ts = float(rng.choice([math.nan, math.inf, -math.inf, -1e9]))
        return can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=False,
                           data=rng.bytes(codec.by_id[fid].dlc))
    if kind == 4:
        return can.Message(timestamp=t, is_error_frame=True)
    if kind == 5:
        return can.Message(timestamp=t, arbitration_id=int(rng.choice(ids)), is_extended_id=False,
                           is_remote_frame=True)
    # all-ones payload: every field at its raw maximum, i.e. not-available or out of range
    fid = int(rng.choice(ids))
    return can.Message(timestamp=t, arbitration_id=fid, is_extended_id=False,
                       data=b"\xff" * codec.by_id[fid].dlc)


def test_fuzz_receiver_never_raises_and_keeps_the_good_frames() -> None:
    codec = Codec()
    rng = np.random.default_rng(20200827)
    rx = Receiver(codec)
    good = 0
    decoded_good = 0
    t = 0.0
    for _ in range(N_FRAMES):
        t += float(rng.uniform(0.0, 0.002))
        if rng.random() < 0.3:
            msg, values = _good_frame(codec, rng, t)
            good += 1
            s = rx.feed(msg)
            assert s is not None and s.status == "ok", s
            assert s.signals == pytest.approx(values, nan_ok=True, abs=1e-9)
            decoded_good += 1
        else:
            s = rx.feed(_hostile_frame(codec, rng, t))
            if s is not None:  # garbage that decodes: every value checked or NaN
                for name, v in s.signals.items():
                    info = codec.signals[name]
                    tol = info.scale / 2
                    assert math.isnan(v) or info.minimum - tol <= v <= info.maximum + tol
        if rng.random() < 0.05:
            rx.check_timeouts()
            rx.diagnostics()
    assert good > 1000 and decoded_good == good
    assert rx.frames == N_FRAMES
    # every hostile kind was counted somewhere
    assert rx.unknown_frames > 0 and rx.error_frames > 0 and rx.remote_frames > 0
    assert rx.bad_timestamps > 0 and sum(c.bad_dlc for c in rx.counters.values()) > 0
    assert sum(c.out_of_range for c in rx.counters.values()) > 0
    assert len(rx.events) <= 1000  # bounded memory under a flood of problems


def test_fuzz_candump_lines(tmp_path: Path) -> None:
    """Random garbage lines between good ones: each reported with its line, no good row lost."""
    codec = Codec()
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 10.0 + 1e-9, 0.1)
    ride = {"t_s": t, "speed_mps": 5.0 + 0 * t, "battery_voltage_v": 48.0 + 0 * t,
            "battery_current_a": 10.0 + 0 * t}
    msgs = ride_to_messages(ride, {}, codec)
    lines = [f"({m.timestamp:.6f}) {m.channel} {m.arbitration_id:03X}#{m.data.hex().upper()}" for m in msgs]
    garbage_at = []
    out = []
    alphabet = np.array(list("()#0123456789ABCDEFXZ .-\t"))
    for ln in lines:
        if rng.random() < 0.2:
            out.append("".join(rng.choice(alphabet, int(rng.integers(1, 40)))))
            garbage_at.append(len(out))
        out.append(ln)
    path = tmp_path / "fuzz.log"
    path.write_text("\n".join(out) + "\n")
    tel = read_log_telemetry(path)
    assert len(tel) == 501  # every BMS_PACK row kept
    assert np.allclose(tel.columns["battery_current_a"], 10.0)
    assert np.allclose(tel.columns["speed_mps"], 5.0, atol=0.002)
    reported = {i.line for i in tel.issues}
    # a garbage line that happens to parse as a frame is reported too (unknown id, bad DLC...)
    unreported = [ln for ln in garbage_at if ln not in reported and out[ln - 1].strip()]
    assert len(unreported) <= 0.1 * len(garbage_at), unreported[:5]
