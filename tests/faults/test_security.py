"""Security (issue 13 item 8): the systemd unit runs unprivileged on a read-only system, the files
private; the recorder's bags are 0700/0600 (tests/faults/test_power_loss.py checks a repaired
one, this a freshly recorded one); ride-id path traversal is refused (test_disk_full.py)."""

from __future__ import annotations

import configparser
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from ridemsgs import feed

import biro_bringup
from biro_bringup.bagio import RecorderConfig, RideRecorder

UNIT = Path(biro_bringup.__file__).parent / "systemd" / "biro.service"


def _service() -> dict[str, list[str]]:
    cp = configparser.RawConfigParser(strict=False, dict_type=_MultiDict)
    cp.optionxform = str
    cp.read(UNIT)
    # (repeated keys arrive joined by newlines)
    return {k: str(v).split("\n") for k, v in cp["Service"].items()}


class _MultiDict(dict):
    """configparser keeps the last of repeated keys; systemd keeps all (ExecStartPre=...)."""

    def __setitem__(self, key, value):
        if key in self and isinstance(value, list) and isinstance(self[key], list):
            self[key].extend(value)
        else:
            super().__setitem__(key, value)


def test_the_unit_runs_unprivileged_on_a_read_only_system() -> None:
    svc = _service()
    one = {k: v[-1] for k, v in svc.items()}
    assert one["User"] not in ("root", "0") and one["Group"] not in ("root", "0")
    assert one["NoNewPrivileges"] == "yes" and one["CapabilityBoundingSet"] == ""
    assert one["ProtectSystem"] == "strict" and one["ProtectHome"] == "yes" and one["PrivateTmp"] == "yes"
    assert one["UMask"] == "0077"
    writable = one["ReadWritePaths"].split()
    assert set(writable) <= {"/var/lib/biro", "/var/log/biro"}
    # what the launcher writes is inside the writable folders: the rides, the state file, the logs
    assert "--record /var/lib/biro/rides" in one["ExecStart"]
    assert any(e.startswith("ROS_LOG_DIR=/var/log/biro") for e in svc["Environment"])
    assert one["IPAddressDeny"] == "any" and one["IPAddressAllow"] == "localhost"  # DDS on the car only
    # only the interface set-up runs privileged ('+'), never the graph
    assert not one["ExecStart"].startswith("+")
    assert all(e.lstrip("-").startswith("+/sbin/ip link set") for e in svc["ExecStartPre"])


def test_systemd_accepts_the_unit_where_it_can_check() -> None:
    if shutil.which("systemd-analyze") is None:
        pytest.skip("no systemd-analyze on this machine (the car has it)")
    r = subprocess.run(["systemd-analyze", "verify", str(UNIT)], capture_output=True, text=True)
    assert "Unknown key" not in r.stderr and "Unknown lvalue" not in r.stderr, r.stderr


def test_recorded_bags_are_private(tmp_path: Path) -> None:
    rec = RideRecorder(RecorderConfig(tmp_path / "rides"), log=lambda t: None)
    for i in range(100):
        feed(rec, i)
    rec.flush()
    bag = rec.current
    live = {f.name: stat.S_IMODE(f.stat().st_mode) for f in bag.iterdir()}
    rec.close()
    assert stat.S_IMODE((tmp_path / "rides").stat().st_mode) == 0o700
    assert stat.S_IMODE(bag.stat().st_mode) == 0o700
    assert set(live.values()) == {0o600}, live  # while recording, too
    assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in bag.iterdir())
