"""Fuzzing (issue 13 item 4): random and mutated CAN frames through the receiver, mutated files
through the telemetry CSV, route, candump and DEM readers. Prints the counts.

    .venv/bin/python bench/fuzz_inputs.py                 # 100 000 frames, 250 mutated files per reader (~2 min)
    .venv/bin/python bench/fuzz_inputs.py --frames 5000 --files 100   # what CI runs (tests/fuzz)

Frames come from hypothesis (`hypothesis.strategies`, driven by `find`-free `example` draws in
batches: random ids/DLCs/payloads/flags/timestamps) and from byte-level mutations of good frames
of the DBC. The outcome of every frame is one of: a good frame decoded (every value in range or
NaN), or a bad frame diagnosed (counted: unknown id, wrong DLC, out of range, error or remote
frame, bad timestamp, or an event). A frame neither decoded nor diagnosed, or any exception, is a
failure. Files: good files mutated (bit flips, cut, duplicated or deleted lines, garbage
inserted, bytes replaced); a reader may return (its issues name what it skipped) or raise
biro_core.errors.BiroInputError (a one-line diagnosis): anything else is a crash.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError


@dataclass
class Tally:
    tried: int = 0
    ok: int = 0  # good input accepted as is
    diagnosed: int = 0  # bad input reported (counted, issues, or BiroInputError)
    silent: int = 0  # neither: a bad input nobody reported
    crashes: int = 0
    kinds: Counter = field(default_factory=Counter)
    examples: list[str] = field(default_factory=list)

    def line(self, name: str) -> str:
        top = ", ".join(f"{k} {v}" for k, v in self.kinds.most_common(6))
        return (f"{name:<22} tried {self.tried:>7}  ok {self.ok:>7}  diagnosed {self.diagnosed:>7}  "
                f"silent {self.silent:>3}  crashes {self.crashes:>3}   ({top})")


# ---- CAN frames --------------------------------------------------------------------------------

def _counters(rx) -> tuple[int, ...]:
    c = rx.counters.values()
    return (rx.unknown_frames, rx.error_frames, rx.remote_frames, rx.bad_timestamps, rx.clock_jumps,
            sum(x.bad_dlc for x in c), sum(x.out_of_range for x in c))


COUNTER_NAMES = ("unknown_id", "error_frame", "remote_frame", "bad_timestamp", "clock_jump", "bad_dlc",
                 "out_of_range")


def _frame_strategy():
    import can
    from hypothesis import strategies as st

    from biro_can_bridge.codec import Codec

    codec = Codec()
    ids = sorted(m.frame_id for m in codec.messages.values())
    stamp = st.one_of(st.floats(0.0, 1e4), st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 1e18]))

    @st.composite
    def frame(draw):
        ext = draw(st.booleans())
        fid = draw(st.one_of(st.sampled_from(ids), st.integers(0, 0x1FFFFFFF if ext else 0x7FF)))
        data = draw(st.binary(min_size=0, max_size=8))
        kind = draw(st.sampled_from(["data"] * 8 + ["error", "remote"]))
        return can.Message(timestamp=draw(stamp), arbitration_id=fid, is_extended_id=ext and fid > 0x7FF,
                           data=data, is_error_frame=kind == "error", is_remote_frame=kind == "remote")

    return codec, st.lists(frame(), min_size=50, max_size=50)


def _mutate_frame(msg, rng: random.Random):
    import can

    data = bytearray(msg.data)
    how = rng.randrange(6)
    if how == 0 and data:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif how == 1:
        data = data[: rng.randrange(len(data) + 1)]
    elif how == 2:
        data = data + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
        data = data[:8]
    elif how == 3 and data:
        data[rng.randrange(len(data))] = rng.choice([0x00, 0xFF, 0x7F, 0x80])
    ts = msg.timestamp if how != 4 else rng.choice([math.nan, -5.0, msg.timestamp - 100.0])
    fid = msg.arbitration_id if how != 5 else msg.arbitration_id ^ (1 << rng.randrange(11))
    return can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=False, data=bytes(data))


def fuzz_frames(n: int, seed: int = 1) -> Tally:
    """n frames: half hypothesis-random, half mutations of good frames of a simulated ride."""
    from hypothesis import HealthCheck, given, settings

    from biro_can_bridge.receiver import Receiver
    from biro_can_bridge.synthesis import ride_to_messages

    codec, frames = _frame_strategy()
    tally = Tally()
    rx = Receiver(codec)

    def one(msg, mutated: bool) -> None:
        tally.tried += 1
        before = _counters(rx)
        events = len(rx.events)
        try:
            s = rx.feed(msg)
        except Exception:  # noqa: BLE001 - what the fuzzer looks for
            tally.crashes += 1
            if len(tally.examples) < 5:
                tally.examples.append(f"{msg!r}: {traceback.format_exc(limit=3)}")
            return
        after = _counters(rx)
        moved = [COUNTER_NAMES[i] for i, (a, b) in enumerate(zip(before, after)) if b > a]
        if moved or len(rx.events) != events and rx.events and rx.events[-1].kind != "clock_gap":
            tally.diagnosed += 1
            tally.kinds.update(moved or [rx.events[-1].kind])
            return
        if s is not None and s.status == "ok":
            for name, v in s.signals.items():
                info = codec.signals[name]
                tol = info.scale / 2
                if not (math.isnan(v) or info.minimum - tol <= v <= info.maximum + tol):
                    tally.silent += 1  # a value out of range passed as good
                    return
            tally.ok += 1
            tally.kinds["decoded"] += 1
            return
        if s is None and msg.arbitration_id in codec.by_id and not msg.is_error_frame and not msg.is_remote_frame:
            # a known id the receiver let pass without a sample: e.g. a unknown-id repeat counts once
            pass
        if s is None and rx.unknown_ids.get(msg.arbitration_id, 0) > 1:
            tally.diagnosed += 1  # a repeat of an unknown id: counted, its event reported once
            tally.kinds["unknown_id"] += 1
            return
        tally.silent += 1
        if len(tally.examples) < 5:
            tally.examples.append(f"silent: {msg!r}")

    batches = max(1, n // 2 // 50)

    @settings(max_examples=batches, database=None, deadline=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(frames)
    def random_frames(batch):
        for m in batch:
            one(m, False)

    random_frames()
    rng = random.Random(seed)
    t = np.arange(0.0, 60.0, 0.1)
    ride = {"t_s": t, "speed_mps": 8.0 + 3.0 * np.sin(t / 5.0), "battery_voltage_v": 48.0 + 0 * t,
            "battery_current_a": 20.0 + 5.0 * np.sin(t), "soc_pct": 80.0 - 0.001 * t}
    good = ride_to_messages(ride, {"crew_mass_kg": "80"}, codec)
    while tally.tried < n:
        m = good[rng.randrange(len(good))]
        one(_mutate_frame(m, rng) if rng.random() < 0.8 else m, True)
        if tally.tried % 500 == 0:
            rx.check_timeouts()
            rx.diagnostics()
    return tally


# ---- files ---------------------------------------------------------------------------------------

def _mutate_bytes(raw: bytes, rng: random.Random) -> bytes:
    b = bytearray(raw)
    for _ in range(rng.randrange(1, 6)):
        how = rng.randrange(7)
        if not b:
            break
        i = rng.randrange(len(b))
        if how == 0:
            b[i] ^= 1 << rng.randrange(8)
        elif how == 1:
            del b[i:]
        elif how == 2:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        elif how == 3:  # duplicate or delete a line
            j = b.find(b"\n", i)
            k = b.rfind(b"\n", 0, i)
            if j > 0 and k >= 0:
                line = bytes(b[k + 1 : j + 1])
                if rng.random() < 0.5:
                    b[j + 1 : j + 1] = line
                else:
                    del b[k + 1 : j + 1]
        elif how == 4:
            b[i] = rng.choice(b",;\t\n\r\"#.-e\x00\xff9")
        elif how == 5:
            b[i : i + 8] = rng.choice([b"nan", b"inf", b"-1e308", b"1e999", b"", b"\xef\xbb\xbf", b"NaN,NaN"])
        else:
            del b[i : i + rng.randrange(1, 200)]
    return bytes(b)


def fuzz_files(name: str, good: Path, reader: Callable[[Path], object], n: int, seed: int, work: Path,
               issues: Callable[[object], int] = lambda r: len(getattr(r, "issues", []) or [])) -> Tally:
    """Mutate `good` n times; `reader(path)` must return or raise BiroInputError."""
    rng = random.Random(seed)
    raw = good.read_bytes()
    tally = Tally()
    base = reader(good)  # the good file reads, with this many issues of its own
    base_issues = issues(base)
    for k in range(n):
        data = _mutate_bytes(raw, rng)
        path = work / f"m{k % 20}{good.suffix}"
        if ".hgt" in good.name:
            path = work / good.name  # the DEM reader takes the tile's origin from its name
        path.write_bytes(data)
        tally.tried += 1
        try:
            result = reader(path)
        except BiroInputError as exc:
            tally.diagnosed += 1
            tally.kinds[str(exc).replace(str(path), "").strip(" :")[:40] or "BiroInputError"] += 1
            continue
        except Exception:  # noqa: BLE001 - what the fuzzer looks for
            tally.crashes += 1
            if len(tally.examples) < 5:
                tally.examples.append(f"{name} mutation {k}: {traceback.format_exc(limit=4)}")
            continue
        if data == raw:
            tally.ok += 1
        elif issues(result) > base_issues:
            tally.diagnosed += 1
            tally.kinds["issues"] += 1
        else:
            tally.ok += 1  # a mutation that is still a valid file (e.g. a digit changed): accepted
            tally.kinds["still valid"] += 1
    return tally


def good_files(work: Path) -> dict[str, Path]:
    """One good file per reader: a simulated ride (CSV + candump log), its route, an SRTM tile."""
    import subprocess

    ride = work / "ride.csv"
    log = work / "ride.log"
    subprocess.run([sys.executable, "-m", "biro_core.cli", "simulate", "--cycle", "ece15", "--seed", "2", "--csv",
                    str(ride), "--can", str(log)], check=True, capture_output=True)
    # keep the files small: the readers' per-row work is what is fuzzed, not their speed
    ride.write_text("".join(ride.read_text().splitlines(keepends=True)[:400]))
    log.write_text("".join(log.read_text().splitlines(keepends=True)[:3000]))
    from biro_core.routefile import route_from_ride, write_route
    from biro_core.telemetry import read_telemetry

    route = work / "route.csv"
    write_route(route, route_from_ride(read_telemetry(ride)))
    import zipfile

    n = 1201  # an SRTM3 tile (the reader checks the size): a tilted plane, zipped as SRTM is shipped
    i = np.arange(n)
    grid = np.rint(300.0 + 400.0 * (1.0 - i / (n - 1))[:, None] - 250.0 * (i / (n - 1))[None, :]).astype(">i2")
    hgt = work / "N49E011.hgt.zip"
    with zipfile.ZipFile(hgt, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("N49E011.hgt", grid.tobytes())
    return {"telemetry CSV": ride, "route": route, "candump log": log, "DEM (.hgt.zip)": hgt}


def readers() -> dict[str, Callable[[Path], object]]:
    from biro_can_bridge.telemetry import read_log_telemetry
    from biro_core.routefile import read_route
    from biro_core.telemetry import read_telemetry
    from biro_elevation.dem import read_hgt

    return {"telemetry CSV": read_telemetry, "route": read_route, "candump log": read_log_telemetry,
            "DEM (.hgt.zip)": read_hgt}


def run(frames: int, files: int, seed: int = 1, out=print) -> dict[str, Tally]:
    results: dict[str, Tally] = {}
    t0 = time.perf_counter()
    results["CAN frames"] = fuzz_frames(frames, seed)
    out(results["CAN frames"].line("CAN frames") + f"  [{time.perf_counter() - t0:.0f} s]")
    with tempfile.TemporaryDirectory(prefix="biro-fuzz-") as tmp:
        work = Path(tmp)
        goods = good_files(work)
        for name, reader in readers().items():
            t0 = time.perf_counter()
            sub = work / name.split()[0]
            sub.mkdir()
            results[name] = fuzz_files(name, goods[name], reader, files, seed, sub)
            out(results[name].line(name) + f"  [{time.perf_counter() - t0:.0f} s]")
    for name, t in results.items():
        for e in t.examples:
            out(f"  {name}: {e}")
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--files", type=int, default=250, help="mutated files per reader")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    res = run(args.frames, args.files, args.seed)
    crashes = sum(t.crashes for t in res.values())
    silent = sum(t.silent for t in res.values())
    print(f"total: {sum(t.tried for t in res.values())} inputs, {crashes} crashes (aim 0), "
          f"{silent} bad inputs not diagnosed (aim 0)")
    return 1 if crashes or silent else 0


if __name__ == "__main__":
    sys.exit(main())
