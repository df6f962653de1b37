<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_bringup</name>
  <version>0.1.0</version>
  <description>Launcher (biro launch), recorder (rosbag2 MCAP via rosbags), bag player, biro export, launch and parameter YAML of the Biro graph.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <!-- rosdep keys; a -pip key where rosdep has no system package (rosdistro rosdep/python.yaml) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>biro_interfaces</exec_depend>
  <exec_depend>biro_core</exec_depend>
  <exec_depend>biro_ros</exec_depend>
  <exec_depend>biro_can_bridge</exec_depend>
  <exec_depend>biro_elevation</exec_depend>
  <exec_depend>biro_dynamics</exec_depend>
  <exec_depend>biro_mpc</exec_depend>
  <exec_depend>biro_predictor</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <!-- colcon: setup.py + setup.cfg + resource/biro_bringup. The venv install (`make setup`) is the root pyproject.toml. -->
    <build_type>ament_python</build_type>
  </export>
</package>
