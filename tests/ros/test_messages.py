"""Message details (issue 15 item 7): effects by name in EnergyEstimate, constants for the
ElevationEstimate `sources` bits, per-cell-or-empty BatteryState.cell_temperature, and a bag
recorded with the previous release's definitions still exports (tests/ros/data/energy_bag_v0)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from ros_helpers import drive

from biro_core.telemetry import read_telemetry

OLD_BAG = Path(__file__).parent / "data" / "energy_bag_v0"  # written with the .msg files of e04c42c


@pytest.mark.ros
def test_energy_estimate_names_each_effect_and_keeps_the_deprecated_arrays_equal(ros_context) -> None:
    from biro_dynamics.node import DynamicsNode

    node = DynamicsNode(context=ros_context)
    sent: list[Any] = []
    node.pub.publish = sent.append
    try:
        drive(node, 500.0, 200, speed=8.0, current_a=30.0)  # 4 s at 8 m/s on the flat
    finally:
        node.destroy_node()
    msg = sent[-1]
    by_name = {e.name: e for e in msg.effects}
    assert {"rolling", "aero"} <= set(by_name)
    assert by_name["rolling"].power_w > 0 and by_name["aero"].power_w > 0  # loads: drawn from the battery
    assert list(msg.effect_names) == [e.name for e in msg.effects]
    assert list(msg.effect_power_w) == [e.power_w for e in msg.effects]
    assert list(msg.effect_energy_j) == [e.energy_j for e in msg.effects]
    assert sum(e.power_w for e in msg.effects) == pytest.approx(msg.modeled_power_w, rel=0.2)


@pytest.mark.ros
def test_elevation_sources_constants_are_the_fusion_bits() -> None:
    from biro_elevation.step import SOURCE_NAMES, SRC_ACCEL, SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE
    from biro_interfaces.msg import ElevationEstimate as E

    assert (E.SOURCE_BAROMETER, E.SOURCE_DEM, E.SOURCE_GNSS, E.SOURCE_PROFILE, E.SOURCE_ACCELEROMETER) == (
        SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE, SRC_ACCEL)
    assert len(SOURCE_NAMES) == 5  # a new fusion source needs its constant in ElevationEstimate.msg


def test_battery_cell_temperature_is_per_cell_or_empty() -> None:
    """The bus has only the pack's min and max sensor: no per-cell values, so none (not [min, max])."""
    from biro_can_bridge import convert
    from biro_can_bridge.receiver import Sample

    s = Sample(message="BMS_PACK", bus_time=1.0, raw_time=1.0, signals={
        "PackVoltage": 50.0, "PackCurrent": 10.0, "PackSoc": 80.0, "BatteryTempMax": 24.0, "BatteryTempMin": 19.0})
    f = convert.battery_fields(s, 111.0)
    assert list(f["cell_temperature"]) == [] and f["temperature"] == 24.0


def test_a_bag_of_the_previous_release_still_exports(tmp_path: Path) -> None:
    csv = tmp_path / "old.csv"
    r = subprocess.run([sys.executable, "-m", "biro_core.cli", "export", str(OLD_BAG), "--csv", str(csv)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    tel = read_telemetry(csv)
    assert len(tel) == 150 and not tel.issues
    assert tel.columns["speed_mps"][0] == pytest.approx(5.0) and tel.columns["battery_current_a"][0] == 20.0


def test_the_old_energy_layout_reads_by_its_own_definition_and_is_not_replayed_as_ours() -> None:
    from rosbags.highlevel import AnyReader

    from biro_bringup.bagio import typestore
    from biro_bringup.player import same_layout

    ours = typestore()
    with AnyReader([OLD_BAG], default_typestore=ours) as reader:
        layouts = {c.topic: same_layout(reader.typestore, ours, c.msgtype) for c in reader.connections}
        old = next(reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages() if c.topic == "/biro/energy")
    assert list(old.effect_names) == ["rolling", "aero"] and not hasattr(old, "effects")
    # motor/battery unchanged, elevation only gained constants: replayed; the old energy is skipped
    assert layouts == {"/biro/motor": True, "/biro/battery": True, "/biro/elevation": True, "/biro/energy": False}
