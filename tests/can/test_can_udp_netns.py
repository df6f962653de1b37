"""python-can udp_multicast across two processes, only inside a network namespace made here.

Never on the host's interfaces (udp_multicast would leave through eth0): the namespace has only
its own loopback. Skips with the reason when namespaces cannot be created (not root, no `ip`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

GROUP = "239.74.163.2"
ROOT = Path(__file__).resolve().parents[2]

RECEIVER = textwrap.dedent(f"""
    import json, sys, time
    from biro_can_bridge.receiver import BusSource, Receiver, open_bus
    rx = Receiver(source=BusSource(lambda: open_bus("udp_multicast", "{GROUP}")))
    rx.poll(timeout=0.0)
    print("ready", flush=True)
    samples = []
    end = time.monotonic() + 8.0
    while time.monotonic() < end and len(samples) < int(sys.argv[1]):
        samples += rx.poll(max_frames=500, timeout=0.05)
    rx.source.close()
    print(json.dumps({{"n": len(samples), "first": samples[0].signals if samples else None,
                      "bus_restarts": rx.source.restarts, "unknown": rx.unknown_frames}}), flush=True)
""")

SENDER = textwrap.dedent(f"""
    import sys, time, can
    sys.path.insert(0, {str(ROOT / "tests" / "can")!r})
    from can_rides import make_ride
    from biro_can_bridge.synthesis import ride_to_messages
    bus = can.Bus(interface="udp_multicast", channel="{GROUP}")
    for m in ride_to_messages(make_ride(1.0), {{"crew_mass_kg": "80"}}):
        bus.send(m)
        time.sleep(0.0005)
    bus.shutdown()
""")


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=20, **kw)


@pytest.fixture
def netns():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command: cannot create a network namespace")
    name = f"biro-test-{os.getpid()}"
    r = _run(["ip", "netns", "add", name])
    if r.returncode != 0:
        pytest.skip(f"cannot create network namespace ({r.stderr.strip() or 'not permitted'})")
    try:
        for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "link", "set", "lo", "multicast", "on"],
                    ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
            r = _run(["ip", "netns", "exec", name, *cmd])
            if r.returncode != 0:
                pytest.skip(f"cannot set up the namespace's loopback: {r.stderr.strip()}")
        yield name
    finally:
        _run(["ip", "netns", "del", name])


def test_udp_multicast_between_two_processes_in_a_namespace(netns: str) -> None:
    pytest.importorskip("msgpack")
    from biro_can_bridge.synthesis import ride_to_messages

    sys.path.insert(0, str(ROOT / "tests" / "can"))
    from can_rides import make_ride

    expected = len(ride_to_messages(make_ride(1.0), {"crew_mass_kg": "80"}))
    py = sys.executable
    rx = subprocess.Popen(["ip", "netns", "exec", netns, py, "-c", RECEIVER, str(expected)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 15.0
        ready = rx.stdout.readline().strip()
        assert ready == "ready", (ready, rx.stderr.read() if rx.poll() is not None else "")
        tx = _run(["ip", "netns", "exec", netns, py, "-c", SENDER])
        assert tx.returncode == 0, tx.stderr
        out, err = rx.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if rx.poll() is None:
            rx.kill()
            rx.wait()
    result = json.loads(out.strip().splitlines()[-1])
    # multicast over loopback in the namespace: lossless at this rate
    assert result["n"] == expected, err
    assert result["unknown"] == 0 and result["bus_restarts"] == 0
    assert result["first"]["PackVoltage"] == pytest.approx(48.0)
