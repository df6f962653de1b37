<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_bringup</name>
  <version>0.1.0</version>
  <description>Launcher (biro launch), recorder (rosbag2 MCAP via rosbags), bag player, biro export, launch and parameter YAML of the Biro graph.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>biro_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <!-- Installed with the project's pyproject.toml (pip install -e .), not colcon. -->
    <build_type>ament_python</build_type>
  </export>
</package>
