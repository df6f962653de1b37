"""The live view: a WebSocket client speaking the Foxglove protocol receives the energy, advice and
range topics of a replay, each advertised with its schema (issue 15 must-show).

The replay is the one tests/conftest.py's ece15_graph shares with tests/e2e and the route-advice test
(one launch of the whole graph costs ~30 s): a simulated ECE-15 ride and its route replayed through
`biro launch --view --route ROUTE --replay LOG --record` (the view moved to a free port by --params),
a client connected meanwhile: the dynamics node publishes /biro/energy, the mpc node /biro/advice and
the predictor /biro/range, nothing in this test. The client does what the Foxglove app does:
serverInfo, advertise (channels with schemaName/schemaEncoding/schema), subscribe, binary messageData
(opcode 1, subscription id, log time, CDR payload). Independent truth: the decoded energy names the
catalog's effects (biro_core.effects); each message is logged at its header stamp and those fall in
the log's bus time; the range is for the route file's length; the advice is along that route.
"""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.ros]
WANT = ("/biro/energy", "/biro/advice", "/biro/range")


@pytest.mark.timeout(400)
def test_foxglove_client_gets_energy_advice_and_range_with_schemas_from_a_replay(ece15_graph) -> None:
    from biro_bringup.bagio import typestore
    from biro_core.effects import CATALOG
    from biro_core.routefile import read_route

    route, log, out = ece15_graph.route, ece15_graph.log, ece15_graph.output
    fox = ece15_graph.foxglove
    if isinstance(fox, BaseException):
        raise AssertionError(f"the Foxglove client failed: {fox!r}") from fox
    assert fox is not None, f"the Foxglove client never finished: {out[-3000:]}"
    channels, got = fox.channels, fox.messages
    assert fox.server_name == "biro"
    assert "started mpc" in out and "started predictor" in out, out[-3000:]  # the graph's own advice and range
    store = typestore()
    for topic, msgtype in (("/biro/energy", "EnergyEstimate"), ("/biro/advice", "Advice"), ("/biro/range", "Range")):
        assert topic in channels, (sorted(channels), out[-3000:])
        c = channels[topic]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("cdr", f"biro_interfaces/msg/{msgtype}",
                                                                        "ros2msg")
        assert len(got.get(topic, ())) >= 3, {t: len(v) for t, v in got.items()}
    assert "EffectEnergy[] effects" in channels["/biro/energy"]["schema"]
    assert "MSG: biro_interfaces/EffectEnergy" in channels["/biro/energy"]["schema"]
    assert "float64 range_m" in channels["/biro/range"]["schema"]
    assert "float64[] horizon_speed_mps" in channels["/biro/advice"]["schema"]
    # the log's bus time: every forwarded message is logged (and stamped) within the replayed ride
    first_bus_ns = int(float(log.read_text().split(")", 1)[0][1:]) * 1e9)
    ride_ns = (first_bus_ns - 1_000_000_000, first_bus_ns + int((ece15_graph.ride_s + 1.0) * 1e9))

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
