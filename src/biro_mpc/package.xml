<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_mpc</name>
  <version>0.1.0</version>
  <description>Eco-driving advice by model predictive control (CasADi) on the physics core.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>biro_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>biro_bringup</exec_depend>

  <export>
    <!-- Installed with the project's pyproject.toml (pip install -e .), not colcon. -->
    <build_type>ament_python</build_type>
  </export>
</package>
