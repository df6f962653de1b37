"""load_ride's registry: the owners' readers are found as entry points, and every refusal is one safe line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biro_core import plugins, readers
from biro_core.errors import BiroInputError
from biro_core.ride import load_ride
from biro_core.telemetry import telemetry_from_columns, write_telemetry


def _csv(path: Path) -> Path:
    t = np.arange(20.0)
    cols = {"t_s": t, "speed_mps": np.full(20, 3.0), "battery_voltage_v": np.full(20, 50.0),
            "battery_current_a": np.full(20, 12.0)}
    write_telemetry(path, telemetry_from_columns(cols, {"vehicle": "biro", "crew_mass_kg": "80"}))
    return path


def _refusal(path: Path) -> str:
    with pytest.raises(BiroInputError) as err:
        load_ride(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.isprintable(), repr(msg)  # one line, no control bytes
    return msg


def test_the_owners_register_their_formats_without_a_core_import() -> None:
    """The bag and CAN-log readers and the slope fusion come from the packages above, as entry points."""
    found = {name: obj for name, obj in plugins.load_group(plugins.READERS_GROUP)[0]}
    assert type(found["rosbag2"]).__module__ == "biro_core.readers"
    assert found["rosbag2"].read.__module__ == "biro_bringup.export"
    assert found["can_log"].read.__module__ == "biro_can_bridge.telemetry"
    assert plugins.load_group(plugins.READERS_GROUP)[1] == ()  # none failed to load
    fuse = plugins.first(plugins.SLOPE_FUSION_GROUP)
    assert (fuse.__module__, fuse.__name__) == ("biro_elevation.fusion", "fuse_ride")
    formats = readers.known_formats()
    assert len(formats) == 3 and formats[-1].startswith("telemetry CSV")


def test_each_kind_goes_to_its_reader(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "ride.csv")
    other = tmp_path / "ride.export"  # no CSV suffix: recognised by its t_s header
    other.write_bytes(csv.read_bytes())
    assert readers.find_reader(csv).name == readers.find_reader(other).name == "telemetry CSV"
    assert len(load_ride(other)) == 20
    (tmp_path / "x.log").write_text("(1.0) can0 130#00\n")
    assert readers.find_reader(tmp_path / "x.log").name == "CAN log"
    assert readers.find_reader(tmp_path).name == "rosbag2 bag"


def test_a_reader_registered_at_run_time_is_asked_first(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "ride.csv")
    seen = []

    def read(p: Path):
        seen.append(p)
        return readers.read_telemetry(p)

    readers.register_reader("mine", lambda p: p.suffix == ".csv", read, "mine (.csv)")
    try:
        assert len(load_ride(csv)) == 20 and seen == [csv]
        assert "mine (.csv)" in readers.known_formats()
    finally:
        readers.unregister_reader("mine")
    assert readers.find_reader(csv).name == "telemetry CSV"


def test_bad_inputs_are_refused_in_one_line_naming_the_file(tmp_path: Path) -> None:
    binary = tmp_path / "ride.bin"
    binary.write_bytes(b"\x00\x01\x1b[2J\x1b]0;owned\x07" * 50)
    binary_csv = tmp_path / "binary.csv"
    binary_csv.write_bytes(binary.read_bytes())
    empty = tmp_path / "empty.log"
    empty.write_bytes(b"")
    latin = tmp_path / "latin.csv"
    latin.write_bytes("t_s,speed_mps,Spannung \xe4\n".encode("latin-1"))
    msg = _refusal(binary)
    assert "ride.bin: no reader for this file; formats known:" in msg
    for kind in ("CAN log", "rosbag2 bag", "telemetry CSV"):
        assert kind in msg
    assert "binary.csv: a binary file, not a telemetry CSV" in _refusal(binary_csv)
    assert "empty.log: empty file" in _refusal(empty)
    assert "latin.csv: missing required column(s) battery_voltage_v, battery_current_a" in _refusal(latin)
    assert "missing.csv: no such file or directory" in _refusal(tmp_path / "missing.csv")


def test_a_reader_that_crashes_on_damaged_input_gives_one_line(tmp_path: Path) -> None:
    def read(p: Path):
        raise UnicodeDecodeError("utf-8", b"\xff\x1b", 0, 1, "invalid start byte \x1b[31m")

    readers.register_reader("fragile", lambda p: p.suffix == ".frag", read, "fragile (.frag)")
    try:
        (tmp_path / "x.frag").write_text("anything")
        msg = _refusal(tmp_path / "x.frag")
    finally:
        readers.unregister_reader("fragile")
    assert msg.startswith(f"{tmp_path / 'x.frag'}: cannot read as fragile (UnicodeDecodeError:")
