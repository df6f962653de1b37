"""The DBC: every signal round-trips at its min, max and sign; our packer equals cantools' own."""

from __future__ import annotations

import math
import re
from pathlib import Path

import cantools
import numpy as np
import pytest

from biro_can_bridge.codec import DBC_PATH, Codec

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


def test_messages_rates_and_rental_frame(codec: Codec) -> None:
    m = codec.messages
    for name in ("MOTOR_L", "MOTOR_R", "PEDALS", "BMS_PACK"):
        assert m[name].cycle_s == pytest.approx(0.020) and m[name].bus == "CAN_Motor"
    assert m["ENV_BME280"].cycle_s == pytest.approx(0.100)
    for name in ("GNSS_POS", "GNSS_STAT", "RENTAL"):
        assert m[name].cycle_s == pytest.approx(1.0) and m[name].bus == "CAN_Comfort"
    # paper section 2: access-control unit under ID 0x44, 5 bytes, every 1000 ms
    assert m["RENTAL"].frame_id == 0x44 and m["RENTAL"].dlc == 5
    assert len({x.frame_id for x in m.values()}) == len(m)


def test_every_signal_documented_with_range(codec: Codec) -> None:
    db = cantools.database.load_file(str(DBC_PATH))
    for msg in db.messages:
        for s in msg.signals:
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum, s.name
            assert s.comment and "Not available" in s.comment, s.name
            assert f"scale {s.scale:g}".replace("1e-07", "1e-7") in s.comment, s.name
    # BME280 pressure fine enough for ~1.7 cm of altitude
    assert codec.signals["AmbientPressure"].scale <= 0.2


def _edge_values(codec: Codec, name: str) -> list[float]:
    s = codec.signals[name]
    vals = [s.minimum, s.maximum, 0.5 * (s.minimum + s.maximum)]
    if s.minimum < 0 < s.maximum:
        vals += [-abs(s.scale) * 7, abs(s.scale) * 7]
    return vals


def test_every_signal_round_trips_at_min_max_and_sign(codec: Codec) -> None:
    db = cantools.database.load_file(str(DBC_PATH))
    checked = 0
    for info in codec.messages.values():
        ct = db.get_message_by_frame_id(info.frame_id)
        for s in info.signals:
            for v in _edge_values(codec, s.name):
                data = codec.encode(info.name, {s.name: v})
                assert len(data) == info.dlc
                dec = codec.decode(info.frame_id, data)
                assert dec.status == "ok", (s.name, v, dec.problems)
                assert dec.signals[s.name] == pytest.approx(v, abs=abs(s.scale) / 2 + 1e-9), (s.name, v)
                if v < 0:
                    assert dec.signals[s.name] < 0  # sign survives
                # independent truth: cantools' own strict encoder gives the same bits
                q = codec.quantize(s.name, np.array([v]))[0]
                others = {o.name: (o.na_raw * o.scale + o.offset) for o in info.signals if o.name != s.name}
                ref = ct.encode({s.name: q, **others}, strict=False)
                assert ref == data, (s.name, v, ref.hex(), data.hex())
                # the other signals of the frame are "not available"
                assert all(math.isnan(dec.signals[o]) for o in others)
                checked += 1
    assert checked >= 28 * 3


def test_packer_equals_cantools_on_random_frames(codec: Codec) -> None:
    db = cantools.database.load_file(str(DBC_PATH))
    rng = np.random.default_rng(1)
    for info in codec.messages.values():
        ct = db.get_message_by_frame_id(info.frame_id)
        n = 200
        cols = {s.name: rng.uniform(s.minimum, s.maximum, n) for s in info.signals}
        frames = codec.pack(info.name, cols, n)
        for i in range(n):
            q = {k: float(codec.quantize(k, v[i : i + 1])[0]) for k, v in cols.items()}
            assert ct.encode(q, strict=True) == frames[i], info.name


def test_docs_table_lists_every_signal(codec: Codec) -> None:
    text = (ROOT / "docs" / "can.md").read_text()
    for name, s in codec.signals.items():
        row = next((ln for ln in text.splitlines() if re.search(rf"\|\s*`?{name}`?\s*\|", ln)), None)
        assert row is not None, f"docs/can.md has no table row for {name}"
        assert f"{s.scale:g}".replace("1e-07", "1e-7") in row, f"docs/can.md row for {name} lacks the scale"


def test_decoder_equals_cantools_on_random_payloads(codec: Codec) -> None:
    """The shift-and-mask decoder gives cantools' raw values (scaled) for any payload."""
    db = cantools.database.load_file(str(DBC_PATH))
    rng = np.random.default_rng(2)
    for info in codec.messages.values():
        ct = db.get_message_by_frame_id(info.frame_id)
        for _ in range(300):
            data = rng.bytes(info.dlc)
            raw = ct.decode(data, decode_choices=False, scaling=False)
            dec = codec.decode(info.frame_id, data)
            for s in info.signals:
                v = dec.signals[s.name]
                if raw[s.name] == s.na_raw:
                    assert math.isnan(v)
                elif not math.isnan(v):
                    assert v == pytest.approx(raw[s.name] * s.scale + s.offset, abs=1e-9), s.name
                else:  # rejected: must really be outside the DBC range
                    phys = raw[s.name] * s.scale + s.offset
                    assert not (s.minimum - s.scale / 2 <= phys <= s.maximum + s.scale / 2), s.name
