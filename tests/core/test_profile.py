"""Profiles are data, validated on load: every error names the file and the key."""

import pytest
import yaml

from biro_core.effects import parse_effect_spec
from biro_core.errors import BiroInputError
from biro_core.profile import PROFILE_DIR, available_profiles, load_profile


def write(tmp_path, mutate):
    data = yaml.safe_load((PROFILE_DIR / "biro.yaml").read_text())
    mutate(data)
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_bundled_profiles_load_and_biro_has_the_contract_values():
    assert {"biro", "bmw_i3"} <= set(available_profiles())
    p = load_profile("biro")
    assert p.vehicle["mass_kg"] == 369 and p.vehicle["wheel_radius_m"] == 0.2526
    assert p.effects["rolling"]["c_r"] == 0.032 and p.effects["aero"]["c_a"] == 0.46
    assert p.effects["battery_resistance"]["r_i_ohm"] == 0.019
    assert p.model == ["inertia", "rolling", "aero", "grade", "motor_losses", "battery_resistance", "regen"]
    assert p.energy_j / 3.6e6 == pytest.approx(4.93, abs=0.01)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["vehicle"].pop("mass_kg"), "missing key.*mass_kg"),
        (lambda d: d["vehicle"].update(mass_kg=-5), "mass_kg.*negative"),
        (lambda d: d["vehicle"].update(wheel_radius_m=3.0), r"wheel_radius_m.*outside"),
        (lambda d: d["vehicle"].update(colour="red"), "unknown key.*colour"),
        (lambda d: d["effects"]["rolling"].update(c_r=0.5), r"c_r.*outside"),
        (lambda d: d["effects"]["rolling"].update(c_x=0.5), "no parameter 'c_x'"),
        (lambda d: d["model"].append("warp"), "unknown effect 'warp'.*catalog"),
        (lambda d: d["battery"].update(min_voltage_v=60.0), "min_voltage_v"),
        (lambda d: d["battery"]["ocv_cell_v"].update({50: 2.0}), "rise with SOC"),
        (lambda d: d["vehicle"].update(mass_kg="heavy"), "must be a number"),
    ],
)
def test_malformed_profile_is_a_clear_error(tmp_path, mutate, message):
    path = write(tmp_path, mutate)
    with pytest.raises(BiroInputError, match=message) as err:
        load_profile(path)
    assert str(path) in str(err.value)


def test_user_profile_from_file_and_round_trip(tmp_path):
    path = write(tmp_path, lambda d: d["vehicle"].update(mass_kg=400))
    p = load_profile(path)
    assert p.vehicle["mass_kg"] == 400
    out = tmp_path / "again.yaml"
    p.save(out, comment="round trip")
    q = load_profile(out)
    assert q.vehicle == p.vehicle and q.effects == p.effects and (q.ocv_cell_v == p.ocv_cell_v).all()


def test_broken_yaml_names_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nvehicle: [1, 2\n")
    with pytest.raises(BiroInputError, match="line"):
        load_profile(path)
    with pytest.raises(BiroInputError, match="unknown profile"):
        load_profile("no_such_profile")


def test_effect_specs_are_checked():
    assert parse_effect_spec("aux_load:power_w=200").values == {"power_w": 200.0}
    with pytest.raises(BiroInputError, match="outside"):
        parse_effect_spec("wind:speed_mps=99")
    with pytest.raises(BiroInputError, match="not a number"):
        parse_effect_spec("aux_load:power_w=lots")
    with pytest.raises(BiroInputError, match="catalog has"):
        parse_effect_spec("magic")


@pytest.mark.parametrize("content,needle", [
    ("name: Größe\n".encode("latin-1"), "line 1: not UTF-8 text (byte 0xf6)"),
    (b"\x00\x01\x1b[2J binary", "a binary file"),
    (b'name: biro\nvehicle: {}\nbattery: {}\nmodel: [rolling]\n"\\e[2J": 1\n', "unknown top-level key(s) \\x1b[2J"),
    (b"name: x\neffects: [1, 2]\nvehicle: {}\nbattery: {}\nmodel: [rolling]\n", None),
])
def test_unreadable_profile_files_are_one_safe_line(tmp_path, content, needle):
    path = tmp_path / "p.yaml"
    path.write_bytes(content)
    with pytest.raises(BiroInputError) as exc:
        load_profile(path)
    msg = str(exc.value)
    assert not any(ord(c) < 32 for c in msg) and "\n" not in msg
    if needle:
        assert needle in msg


def test_a_folder_is_not_a_profile(tmp_path):
    with pytest.raises(BiroInputError, match="is a folder"):
        load_profile(tmp_path)
