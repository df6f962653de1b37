"""`biro launch --replay` refuses what the graph cannot play, in one line, before any node starts.

Real processes: `biro launch` with a bad source must exit 2 within seconds and start no node (no ROS
log line, no node output); a good source passes the check (tested in-process, nothing is launched).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from biro_bringup.cli import check_replay_source
from biro_core.errors import BiroInputError


def _empty_bag(out: Path) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP):
        pass
    return out


@pytest.mark.parametrize("kind", ["bag", "mcap", "candump"])
def test_good_sources_pass(cli_inputs, kind):
    assert check_replay_source(str(cli_inputs[kind])) == cli_inputs[kind]


def test_bad_sources_say_why(cli_inputs, tmp_path):
    cases = {
        cli_inputs["csv"]: "telemetry CSV is not replayed",
        cli_inputs["nobag"]: "not a rosbag2 bag",
        cli_inputs["missing"]: "no such file",
        _empty_bag(tmp_path / "empty_bag"): "holds no messages",
    }
    words = tmp_path / "words.log"
    words.write_text("this is not\na candump log\n")
    cases[words] = "no CAN frame"
    binary_log = tmp_path / "binary.log"
    binary_log.write_bytes(cli_inputs["binary"].read_bytes())
    cases[binary_log] = "binary file"
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    cases[broken] = "cannot open"
    cases[cli_inputs["bag"].parent] = "holds 1 bag.s., give one: ride_20260101T000000Z"
    for path, why in cases.items():
        with pytest.raises(BiroInputError, match=why):
            check_replay_source(str(path))


def test_real_process_refuses_a_csv_before_starting_a_node(cli_inputs, tmp_path):
    start = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", "launch", "--replay", str(cli_inputs["csv"]),
                        "--record", str(tmp_path / "rec")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--replay" in r.stderr
    assert r.stdout == ""  # the launcher prints a line for every node it starts: none started
    assert not (tmp_path / "rec").exists()
    assert time.monotonic() - start < 30
