<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_dynamics</name>
  <version>0.1.0</version>
  <description>Live energy model of the Biro: measured battery power against the physics core's model, per effect, on /biro/energy.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <!-- rosdep keys; a -pip key where rosdep has no system package (rosdistro rosdep/python.yaml) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>biro_interfaces</exec_depend>
  <exec_depend>biro_core</exec_depend>
  <exec_depend>biro_ros</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <!-- colcon: setup.py + setup.cfg + resource/biro_dynamics. The venv install (`make setup`) is the root pyproject.toml. -->
    <build_type>ament_python</build_type>
  </export>
</package>
