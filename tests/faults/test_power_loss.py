"""Power loss of the recorder (issue 13 item 2): after a kill -9 mid-chunk, and after a torn last
write, the bag opens with `biro export` and `biro diagnose`; at most the last chunk is lost and
the tools say so; the recorder repairs such bags itself at its next start."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ridemsgs import WRITER

from biro_bringup.bagio import is_closed, read_messages, repair_bags

HERE = Path(__file__).resolve().parent



def biro(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "biro_core.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def cut_bag(tmp_path_factory) -> tuple[Path, int]:
    """A bag whose writer was killed -9 mid-chunk after >= 1000 samples and >= 2 whole chunks; (bag, samples
    flushed for sure). Two chunks at least: on a fast machine the first flush alone holds 1000 samples, and a bag
    of one chunk has no 'last chunk' to tear apart from the first (which holds the schemas)."""
    out = tmp_path_factory.mktemp("power") / "rides"
    p = subprocess.Popen([sys.executable, "-c", WRITER.format(here=str(HERE), out=str(out))], stdout=subprocess.PIPE,
                         text=True)
    try:
        written, flushes, deadline = 0, 0, time.monotonic() + 60
        while (written < 1000 or flushes < 2) and time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            written, flushes = int(line), flushes + 1
        assert written >= 1000 and flushes >= 2, f"writer too slow: {written} samples in {flushes} flushes"
        time.sleep(0.1)  # into the next chunk: kill -9 while it is being filled
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    [bag] = out.iterdir()
    return bag, written


def _samples(bag: Path) -> list[int]:
    return [t for topic, _ty, t, _m in read_messages(bag, ["/biro/battery"])]


def test_export_and_diagnose_open_a_bag_cut_by_kill_9_and_say_so(cut_bag, tmp_path) -> None:
    bag, written = cut_bag
    assert not is_closed(bag)
    res = biro("export", bag, "--csv", tmp_path / "ride.csv")
    assert res.returncode == 0, res.stderr
    assert "cut short" in res.stdout and "at most the last chunk (<= 0.25 s of messages)" in res.stdout, res.stdout
    res = biro("diagnose", bag)
    assert res.returncode == 0, res.stderr
    assert "cut short" in res.stderr and "repaired" in res.stderr
    assert not is_closed(bag)  # the readers repaired a copy: the recording itself is the recorder's


def test_at_most_the_last_chunk_is_lost(cut_bag) -> None:
    bag, flushed = cut_bag
    import shutil

    copy = bag.parent.parent / "copy" / bag.name
    shutil.copytree(bag, copy)
    [r] = repair_bags(copy.parent)
    kept = _samples(copy)
    # contiguous from the start, nothing garbled ...
    assert kept == sorted(kept) and len(set(kept)) == len(kept)
    assert all(b - a == pytest.approx(2e7, abs=1e3) for a, b in zip(kept, kept[1:]))
    # ... every sample of every flushed chunk survived: only the chunk being filled was lost
    assert len(kept) >= flushed, (len(kept), flushed)
    assert r.messages == sum(1 for _ in read_messages(copy)) and is_closed(copy)
    assert "at most the last chunk (<= 0.25 s of messages)" in str(r)  # the bag's own flush period


def _chunks(mcap: Path) -> list[tuple[int, int]]:
    """[(offset, message_start_time ns)] of the Chunk records (opcode 0x06) of an MCAP file, in file order."""
    import struct

    data = mcap.read_bytes()
    pos, found = 8, []
    while pos + 9 <= len(data):
        op, size = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:
            found.append((pos, struct.unpack_from("<Q", data, pos + 9)[0]))
        if op == 0x02:
            break
        pos += 9 + size
    assert found
    return found


def _last_chunk(mcap: Path) -> tuple[int, int]:
    """(offset, message_start_time ns) of the last Chunk record of an MCAP file."""
    return _chunks(mcap)[-1]


def test_a_torn_last_write_is_cut_and_reported(cut_bag, tmp_path) -> None:
    """Power lost in the middle of the chunk's write: the file ends inside a record."""
    import shutil

    bag, _written = cut_bag
    torn = tmp_path / "rides" / bag.name
    shutil.copytree(bag, torn)
    [mcap] = torn.glob("*.mcap")
    before = _samples(torn)
    offset, chunk_start_ns = _last_chunk(mcap)
    with mcap.open("r+b") as f:
        f.truncate(offset + 100)  # power lost 100 bytes into the last chunk's write
    res = biro("export", torn, "--csv", tmp_path / "torn.csv")
    assert res.returncode == 0, res.stderr
    assert "bytes of a torn last write dropped" in res.stdout
    [r] = repair_bags(torn.parent)
    after = _samples(torn)
    # exactly the torn chunk is lost, nothing before it
    assert r.bytes_dropped > 0 and after == [t for t in before if t < chunk_start_ns] and len(after) < len(before)
    assert is_closed(torn)
    assert stat.S_IMODE(torn.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in torn.iterdir())


def test_a_bag_torn_in_its_first_chunk_is_repaired_empty_and_readable(cut_bag, tmp_path) -> None:
    """Power lost while the first chunk was written: its schema records went with it. The repaired bag keeps the
    topics with the recorder's own definitions and no messages, so readers open it and say nothing survived,
    instead of refusing it for a type-hash mismatch (seen in the fault table after a recorder killed twice)."""
    import shutil

    from rosbags.highlevel import AnyReader

    bag, _written = cut_bag
    torn = tmp_path / "rides" / bag.name
    shutil.copytree(bag, torn)
    [mcap] = torn.glob("*.mcap")
    with mcap.open("r+b") as f:
        f.truncate(_chunks(mcap)[0][0] + 100)
    res = biro("export", torn, "--csv", tmp_path / "torn.csv")
    assert res.returncode == 2 and "cut short before any message was on disk whole" in res.stderr, res.stderr
    assert "0 messages kept" in res.stderr and res.stderr.count("\n") == 1, res.stderr  # one line
    [r] = repair_bags(torn.parent)
    assert r.messages == 0 and is_closed(torn)
    with AnyReader([torn]) as reader:
        assert sorted((c.topic, c.msgcount) for c in reader.connections) == [("/biro/battery", 0), ("/biro/motor", 0)]


@pytest.mark.ros
def test_the_recorder_repairs_cut_bags_at_its_start(cut_bag, tmp_path, ros_context) -> None:
    import shutil

    from rclpy.parameter import Parameter

    from biro_bringup.recorder import RecorderNode

    bag, _written = cut_bag
    rides = tmp_path / "rides"
    shutil.copytree(bag, rides / bag.name)
    node = RecorderNode(context=ros_context, parameter_overrides=[Parameter("output_dir", value=str(rides))])
    try:
        assert is_closed(rides / bag.name)
        [r] = node.repairs
        [status] = node._statuses()
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == bytes([1]) and "cut short" in values["repaired_at_start"]
        assert r.messages > 0
    finally:
        node.close()
        node.destroy_node()
