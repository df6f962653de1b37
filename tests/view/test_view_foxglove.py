"""The live view: a WebSocket client speaking the Foxglove protocol receives the energy, advice and
range topics of a replay, each advertised with its schema (issue 15 must-show).

The first minute of the repository's sample ride replays through the whole graph with
`biro launch --view --route bags/sample_route.csv --replay` (the view moved to a free port by
--params): the dynamics node publishes /biro/energy, the mpc node /biro/advice and the predictor
/biro/range, nothing in this test. The client does what the Foxglove app does: serverInfo,
advertise (channels with schemaName/schemaEncoding/schema), subscribe, binary messageData (opcode 1,
subscription id, log time, CDR payload). Independent truth: the decoded energy names the catalog's
effects (biro_core.effects); each message is logged at its header stamp and those fall in the log's
bus time; the range is for the route file's length; the advice is along that route.
"""

from __future__ import annotations

import asyncio
import gzip
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.ros]
WANT = ("/biro/energy", "/biro/advice", "/biro/range")
REPO = Path(__file__).resolve().parents[2]
RIDE_S = 60.0  # of the sample ride, replayed at RATE: a few seconds of wall time once the graph is up
RATE = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _view_params(tmp: Path, port: int) -> Path:
    """A --params file moving the view to a free port (parallel test runs must not share 8765)."""
    out = tmp / "params.yaml"
    out.write_text(yaml.safe_dump({"view": {"ros__parameters": {"port": port}}}))
    return out


async def _watch(port: int, deadline: float) -> tuple[dict, dict[str, list[tuple[int, bytes]]], str]:
    """Connect as the Foxglove app does; return the advertised channels by topic and the messages."""
    import websockets

    ws = None
    while ws is None:
        try:  # the SDK's server speaks the v1 protocol under the subprotocol name foxglove.sdk.v1
            ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                          subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"])
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    channels: dict[str, dict] = {}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in WANT}
    by_sub: dict[int, str] = {}
    info = ""
    async with ws:
        while time.monotonic() < deadline and not all(len(got[t]) >= 3 for t in WANT):
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the replay ended and the graph stopped
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg["name"]
                elif msg["op"] == "advertise":
                    for c in msg["channels"]:
                        if c["topic"] in WANT and c["topic"] not in channels:
                            channels[c["topic"]] = c
                    if len(channels) == len(WANT) and not by_sub:  # one subscribe, for the three
                        by_sub = {i: t for i, t in enumerate(WANT, start=1)}
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": i, "channelId": channels[t]["id"]} for i, t in by_sub.items()]}))
            elif frame[0] == 1:  # messageData: opcode, uint32 subscription id, uint64 log time, payload
                sub, log_ns = struct.unpack_from("<IQ", frame, 1)
                if sub in by_sub:
                    got[by_sub[sub]].append((log_ns, bytes(frame[13:])))
    return channels, got, info


def _short_sample_ride(tmp: Path, seconds: float) -> Path:
    """The first `seconds` of the repository's sample ride (the ride bags/sample_route.csv describes),
    as a candump log: the same bus data the demo replays, cut so the test stays short."""
    src = REPO / "bags" / "sample_ride.log.gz"
    out = tmp / "sample_start.log"
    t0 = None
    with gzip.open(src, "rt") as f, out.open("w") as w:
        for line in f:
            t = float(line[1:line.index(")")])
            t0 = t if t0 is None else t0
            if t - t0 > seconds:
                break
            w.write(line)
    return out


@pytest.mark.timeout(240)
def test_foxglove_client_gets_energy_advice_and_range_with_schemas_from_a_replay(tmp_path: Path) -> None:
    from biro_bringup.bagio import typestore
    from biro_core.effects import CATALOG
    from biro_core.routefile import read_route

    route = REPO / "bags" / "sample_route.csv"
    log = _short_sample_ride(tmp_path, RIDE_S)
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--view", "--params",
                             str(_view_params(tmp_path, port)), "--replay", str(log), "--route", str(route),
                             "--rate", str(RATE)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        channels, got, info = asyncio.run(_watch(port, time.monotonic() + 150.0))
    finally:
        try:
            out, _ = proc.communicate(timeout=150)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out[-3000:]
    assert info == "biro"
    assert "started mpc" in out and "started predictor" in out, out[-3000:]  # the graph's own advice and range
    store = typestore()
    for topic, msgtype in (("/biro/energy", "EnergyEstimate"), ("/biro/advice", "Advice"), ("/biro/range", "Range")):
        c = channels[topic]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("cdr", f"biro_interfaces/msg/{msgtype}",
                                                                        "ros2msg")
        assert len(got[topic]) >= 3, {t: len(v) for t, v in got.items()}
    assert "EffectEnergy[] effects" in channels["/biro/energy"]["schema"]
    assert "MSG: biro_interfaces/EffectEnergy" in channels["/biro/energy"]["schema"]
    assert "float64 range_m" in channels["/biro/range"]["schema"]
    assert "float64[] horizon_speed_mps" in channels["/biro/advice"]["schema"]
    # the log's bus time: every forwarded message is logged (and stamped) within the replayed ride
    first_bus_ns = int(float(log.read_text().split(")", 1)[0][1:]) * 1e9)
    ride_ns = (first_bus_ns - 1_000_000_000, first_bus_ns + int((RIDE_S + 1.0) * 1e9))

    def decoded(topic: str, msgtype: str) -> list:
        out_msgs = []
        for log_ns, data in got[topic]:
            m = store.deserialize_cdr(data, f"biro_interfaces/msg/{msgtype}")
            assert log_ns == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec  # logged at ride time
            out_msgs.append(m)
        return out_msgs

    energy = decoded("/biro/energy", "EnergyEstimate")
    by_name = {e.name: e.power_w for e in energy[-1].effects}
    assert {"rolling", "aero", "grade"} <= set(by_name) and set(by_name) & set(CATALOG), by_name
    assert by_name == dict(zip(energy[-1].effect_names, energy[-1].effect_power_w))  # the names, not indices
    for topic in WANT:  # all on the ride's clock: none stamped 0 before the first /clock, none on the wall's
        stamps = [log_ns for log_ns, _ in got[topic]]
        assert all(ride_ns[0] <= s <= ride_ns[1] for s in stamps), (topic, stamps, ride_ns)
    # the predictor's range: for this route (its length), an interval around its total
    length_m = read_route(route).length_m
    for r in decoded("/biro/range", "Range"):
        assert r.route_distance_m == pytest.approx(length_m)
        assert 0.0 <= r.fraction <= 1.0 and r.total_p05_j <= r.total_energy_j <= r.total_p95_j
        assert r.physics_only  # no history given: said so
    # the mpc node's advice along the route: a mode it knows, a horizon from the measured speed
    for a in decoded("/biro/advice", "Advice"):
        assert a.mode in ("eco", "track") and 0.0 <= a.distance_m <= length_m
        assert all(0.0 <= v < 40.0 for v in a.horizon_speed_mps)
        # a solved advice carries its horizon; a fallback (solver overran on a loaded machine) the last
        # plan shifted, which is empty before the first solve
        assert a.fallback or len(a.horizon_speed_mps) > 1, a
    assert "started view" in out
    assert "can_bridge configured" in out and "can_bridge active" in out  # the launcher drove its lifecycle
