"""The live view: a WebSocket client speaking the Foxglove protocol receives the energy, advice and
range topics of a replay, each advertised with its schema.

A ride simulated on ECE-15 replays through the graph with `biro launch --view --replay` (the
view moved to a free port by --params). The client does what the Foxglove app
does: serverInfo, advertise (channels with schemaName/schemaEncoding/schema), subscribe, binary
messageData (opcode 1, subscription id, log time, CDR payload). /biro/energy comes from the
graph's dynamics node; /biro/advice and /biro/range are published by this test (the advice only
runs with --route, the range with the predictor), with values the test checks come back.
Independent truth: the decoded energy names the catalog's effects (biro_core.effects), and its
stamps are the ride's bus time; advice/range carry the test's own values.
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from biro_core.cli import main

pytestmark = [pytest.mark.ros]
WANT = ("/biro/energy", "/biro/advice", "/biro/range")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _view_params(tmp: Path, port: int) -> Path:
    """A --params file moving the view to a free port (parallel test runs must not share 8765)."""
    out = tmp / "params.yaml"
    out.write_text(yaml.safe_dump({"view": {"ros__parameters": {"port": port}}}))
    return out


def _publish_advice_and_range(stop: threading.Event) -> None:
    """What the mpc and predictor nodes would publish, with recognisable values, at 5 Hz."""
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from biro_interfaces.msg import Advice, Range

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("view_test_publisher", context=ctx)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    adv = node.create_publisher(Advice, "/biro/advice", qos)
    rng = node.create_publisher(Range, "/biro/range", qos)
    try:
        while not stop.is_set():
            a = Advice(mode="eco", advised_speed_mps=7.5)
            a.header.stamp.sec = 1_600_000_000
            rng_msg = Range(fraction=0.25, range_m=12345.0, route_distance_m=4000.0)
            rng_msg.header.stamp.sec = 1_600_000_000
            adv.publish(a)
            rng.publish(rng_msg)
            time.sleep(0.2)
    finally:
        node.destroy_node()
        ctx.try_shutdown()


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


@pytest.mark.timeout(240)
def test_foxglove_client_gets_energy_advice_and_range_with_schemas_from_a_replay(tmp_path: Path) -> None:
    from biro_bringup.bagio import typestore
    from biro_core.effects import CATALOG

    log = tmp_path / "ride.log"
    assert main(["simulate", "--cycle", "ece15", "--csv", str(tmp_path / "r.csv"), "--can", str(log)]) == 0
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "biro_core.cli", "launch", "--view", "--params",
                             str(_view_params(tmp_path, port)), "--replay", str(log), "--rate", "10"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stop = threading.Event()
    pub = threading.Thread(target=_publish_advice_and_range, args=(stop,), daemon=True)
    pub.start()
    try:
        channels, got, info = asyncio.run(_watch(port, time.monotonic() + 120.0))
    finally:
        stop.set()
        pub.join(timeout=10)
        try:
            out, _ = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out[-3000:]
    assert info == "biro"
    store = typestore()
    for topic, msgtype in (("/biro/energy", "EnergyEstimate"), ("/biro/advice", "Advice"), ("/biro/range", "Range")):
        c = channels[topic]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("cdr", f"biro_interfaces/msg/{msgtype}",
                                                                        "ros2msg")
        assert len(got[topic]) >= 3, {t: len(v) for t, v in got.items()}
    assert "EffectEnergy[] effects" in channels["/biro/energy"]["schema"]
    assert "MSG: biro_interfaces/EffectEnergy" in channels["/biro/energy"]["schema"]
    log_ns, data = got["/biro/energy"][-1]
    energy = store.deserialize_cdr(data, "biro_interfaces/msg/EnergyEstimate")
    by_name = {e.name: e.power_w for e in energy.effects}
    assert {"rolling", "aero", "grade"} <= set(by_name) and set(by_name) & set(CATALOG), by_name
    assert by_name == dict(zip(energy.effect_names, energy.effect_power_w))  # the names, not indices
    stamp_ns = energy.header.stamp.sec * 1_000_000_000 + energy.header.stamp.nanosec
    assert log_ns == stamp_ns  # logged at ride (bus) time, as the bags index it
    rng = store.deserialize_cdr(got["/biro/range"][-1][1], "biro_interfaces/msg/Range")
    assert (rng.fraction, rng.range_m, rng.route_distance_m) == (0.25, 12345.0, 4000.0)
    adv = store.deserialize_cdr(got["/biro/advice"][-1][1], "biro_interfaces/msg/Advice")
    assert (adv.mode, adv.advised_speed_mps) == ("eco", 7.5)
    assert "started view" in out
    assert "can_bridge configured" in out and "can_bridge active" in out  # the launcher drove its lifecycle
