"""Every src/biro_* ROS package keeps a valid package.xml (format 3); the messages import.
(What colcon needs beyond package.xml: tests/ros_packaging.)"""

from __future__ import annotations

from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
ROS_PACKAGES = ["biro_bringup", "biro_can_bridge", "biro_core", "biro_dynamics", "biro_elevation", "biro_fleet",
                "biro_interfaces", "biro_mpc", "biro_predictor", "biro_ros"]


@pytest.mark.parametrize("name", ROS_PACKAGES)
def test_package_xml(name: str) -> None:
    catkin_pkg = pytest.importorskip("catkin_pkg.package", reason="catkin_pkg missing: run `make setup`")
    pkg = catkin_pkg.parse_package(str(SRC / name / "package.xml"))
    assert pkg.name == name and pkg.package_format == 3
    assert pkg.licenses == ["Apache-2.0"]
    build_type = [e.content for e in pkg.exports if e.tagname == "build_type"]
    assert build_type == (["ament_cmake"] if name == "biro_interfaces" else ["ament_python"])
    if name == "biro_interfaces":
        assert [g.name for g in pkg.member_of_groups] == ["rosidl_interface_packages"]
        msgs = sorted(p.stem for p in (SRC / name / "msg").glob("*.msg"))
        assert msgs == ["Advice", "EffectEnergy", "ElevationEstimate", "EnergyEstimate", "GnssStatus", "MotorState",
                        "Range", "RentalInfo"]
        cmake = (SRC / name / "CMakeLists.txt").read_text()
        assert all(f'"msg/{m}.msg"' in cmake for m in msgs)


@pytest.mark.ros
def test_interface_fields_as_agreed() -> None:
    from biro_interfaces.msg import EnergyEstimate, GnssStatus, MotorState, RentalInfo

    e = EnergyEstimate(effect_names=["rolling", "aero"], effect_power_w=[1.0, 2.0], effect_energy_j=[3.0, 4.0],
                       measured_soc=float("nan"), over_demand=True)
    assert list(e.effect_names) == ["rolling", "aero"] and e.over_demand
    assert set(MotorState.get_fields_and_field_types()) == {
        "header", "wheel_speed_left_radps", "wheel_speed_right_radps", "vehicle_speed_mps", "motor_current_left_a",
        "motor_current_right_a", "motor_torque_left_nm", "motor_torque_right_nm", "inverter_temp_left_k",
        "inverter_temp_right_k", "accel_pedal", "brake_pedal"}
    assert GnssStatus.get_fields_and_field_types()["satellites"] == "uint8"
    assert RentalInfo.get_fields_and_field_types() == {"header": "std_msgs/Header", "rental_id": "uint32",
                                                       "occupants": "uint8", "crew_mass_kg": "double"}
