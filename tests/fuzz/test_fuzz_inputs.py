"""Fuzzing in CI, bounded (issue 13 item 4): hypothesis-random and mutated CAN frames through the
receiver, mutated telemetry CSV / route / candump / zipped SRTM files through their readers: no
crash, and every bad input diagnosed (counted, reported as an issue, or a BiroInputError).
The 100 000-frame run is bench/fuzz_inputs.py; BIRO_FUZZ_FULL=1 runs it here instead."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "fuzz_inputs.py"
FULL = os.environ.get("BIRO_FUZZ_FULL") == "1"


def _bench():
    spec = importlib.util.spec_from_file_location("fuzz_inputs", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_inputs"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.timeout(900 if FULL else 180)
def test_fuzzed_frames_and_files_never_crash_and_are_all_diagnosed() -> None:
    pytest.importorskip("hypothesis")
    fz = _bench()
    lines: list[str] = []
    res = fz.run(100_000 if FULL else 3000, 250 if FULL else 40, seed=7, out=lines.append)
    print("\n" + "\n".join(lines))
    for name, t in res.items():
        assert t.crashes == 0, f"{name}: {t.examples}"
        assert t.silent == 0, f"{name}: {t.examples}"
        assert t.tried and t.diagnosed > 0.5 * t.tried, t.line(name)  # the mutations are mostly bad inputs
    frames = res["CAN frames"]
    # every kind of bad frame was met and counted, and good frames still decode
    assert {"unknown_id", "bad_dlc", "out_of_range", "bad_timestamp", "decoded"} <= set(frames.kinds)
