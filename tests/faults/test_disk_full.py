"""A full disk (issue 13 item 3), on a real small filesystem: a tmpfs mounted for the test (root
only; skipped with the reason otherwise). The recorder closes its bag cleanly, reports it, keeps
going (nothing raises: the other nodes are separate processes and keep estimating), resumes in a
new bag when space returns, and nothing written before is lost. Plus the oldest-first retention
policy and the bag-name check (a ride id cannot lead outside the record folder)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import time
from pathlib import Path

import pytest
from ridemsgs import feed

from biro_bringup.bagio import RecorderConfig, RideRecorder, bag_dir_in, free_mb, is_closed, read_messages
from biro_core.errors import BiroInputError

SIZE_MB = 6


@pytest.fixture
def small_fs(tmp_path: Path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SIZE_MB}m,mode=0700", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a {SIZE_MB} MB tmpfs for the disk-full test (needs root): {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _digest(bag: Path) -> dict[str, str]:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in bag.iterdir() if f.suffix == ".mcap"}


def test_full_disk_closes_the_bag_pauses_and_resumes_losing_nothing_written(small_fs: Path) -> None:
    out = small_fs / "rides"
    logs: list[str] = []
    rec = RideRecorder(RecorderConfig(out, flush_interval_s=3600.0, min_free_mb=1.0, resume_free_mb=2.0),
                       log=logs.append)
    filler = small_fs / "filler"
    filler.write_bytes(b"\0" * int((free_mb(small_fs) - 1.6) * 1e6))  # ~0.6 MB left above the reserve
    i = 0
    while not rec.disk_full:
        feed(rec, i)
        i += 1
        if i % 25 == 0:
            rec.flush()  # the recorder's 1 Hz flush, here every 0.5 s of ride
        assert i < 100_000, "the disk never filled"
    first = rec.bags[0]
    assert rec.current is None and is_closed(first)  # closed cleanly, full summary written
    written = sum(1 for _ in read_messages(first))
    assert written == sum(rec.counts.values()) > 1000  # all that was handed over before the pause
    assert any("disk full" in t for t in logs)
    digest = _digest(first)
    paused_at = i
    for _ in range(200):  # the graph goes on; the recorder counts what it cannot record
        feed(rec, i)
        i += 1
    rec.flush()
    assert rec.disk_full and rec.lost_disk_full >= 400 and len(rec.bags) == 1
    filler.unlink()  # space returns
    t_space = time.monotonic()
    while len(rec.bags) == 1:
        feed(rec, i)
        i += 1
        if i % 25 == 0:
            rec.flush()
    resume_s = time.monotonic() - t_space
    for _ in range(100):
        feed(rec, i)
        i += 1
    rec.close()
    second = rec.bags[1]
    assert is_closed(second) and _digest(first) == digest  # nothing written before is lost or changed
    stamps = [t for _tp, _ty, t, _m in read_messages(second, ["/biro/battery"])]
    assert stamps[0] > 1_767_225_600e9 + paused_at * 2e7  # the new bag starts after the pause
    print(f"\ndisk full after {written} messages ({paused_at} samples); {rec.lost_disk_full} messages not "
          f"recorded while full; recording resumed {resume_s * 1e3:.0f} ms after space returned "
          f"(at the next flush); first bag byte-identical ({sum(f.stat().st_size for f in first.iterdir())} B)")


@pytest.mark.ros
def test_the_recorder_node_reports_a_full_disk_on_diagnostics(small_fs: Path, ros_context) -> None:
    from rclpy.parameter import Parameter

    from biro_bringup.recorder import RecorderNode

    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(small_fs / "rides")), Parameter("min_free_mb", value=float(SIZE_MB + 1))])
    try:
        feed(node.rec, 0)  # the first message finds too little space: nothing opened, paused
        [status] = node._statuses()
        assert status.level == bytes([2]) and "disk full" in status.message
        values = {kv.key: kv.value for kv in status.values}
        assert values["disk_full"] == "True" and values["not_recorded_disk_full"] == "2"
    finally:
        node.close()
        node.destroy_node()


def test_retention_deletes_the_oldest_closed_bags_first(tmp_path: Path) -> None:
    rec = RideRecorder(RecorderConfig(tmp_path, flush_interval_s=3600.0, park_time_s=1.0, preroll_s=0.0),
                       log=lambda t: None)
    for k in range(4):  # four rides, 5 min apart
        rec._open(int((1_767_225_600 + 300 * k) * 1e9))
        for i in range(300):
            feed(rec, 15000 * k + i)
        rec.close()
    sizes = [sum(f.stat().st_size for f in b.iterdir()) / 1e6 for b in rec.bags]
    rec.config.retention_max_mb = sum(sizes[2:]) + 0.01  # room for the two newest only
    rec._open(int((1_767_225_600 + 1500) * 1e9))  # a fifth ride starts: the policy runs, never on it
    assert rec.deleted == rec.bags[:2]
    assert [b.exists() for b in rec.bags] == [False, False, True, True, True]
    rec.close()


@pytest.mark.parametrize("name", ["../escape", "a/b", "..", ".", ".hidden", "/etc/passwd", "x\0y", ""])
def test_a_ride_id_leading_outside_the_record_folder_is_refused(tmp_path: Path, name: str) -> None:
    with pytest.raises(BiroInputError, match="refused"):
        bag_dir_in(tmp_path, name)
    assert not any(tmp_path.iterdir()) and not (tmp_path.parent / "escape").exists()


def test_a_plain_ride_id_is_a_folder_inside(tmp_path: Path) -> None:
    assert bag_dir_in(tmp_path, "ride_20260101T000000Z_4711") == tmp_path.resolve() / "ride_20260101T000000Z_4711"
    assert os.path.commonpath([bag_dir_in(tmp_path, "x..y"), tmp_path.resolve()]) == str(tmp_path.resolve())
