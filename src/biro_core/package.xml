<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_core</name>
  <version>0.1.0</version>
  <description>Pure-Python physics core of the Biro (no ROS): effect catalog, battery, simulation, estimation, diagnosis, fitting, MPC, prediction.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <!-- rosdep keys; a -pip key where rosdep has no system package (rosdistro rosdep/python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-filterpy-pip</exec_depend>
  <exec_depend>python3-openpyxl-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <!-- colcon: setup.py + setup.cfg + resource/biro_core. The venv install (`make setup`) is the root pyproject.toml. -->
    <build_type>ament_python</build_type>
  </export>
</package>
