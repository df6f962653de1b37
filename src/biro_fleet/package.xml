<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_fleet</name>
  <version>0.1.0</version>
  <description>Fleet analysis on Dask (`biro fleet`): every ride diagnosed, each car's parameters tracked ride by ride, changes flagged, Parquet tables and an HTML report.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>
  <!-- rosdep keys; a -pip key where rosdep has no system package (rosdistro rosdep/python.yaml) -->
  <exec_depend>biro_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-dask-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <!-- colcon: setup.py + setup.cfg + resource/biro_fleet. The venv install (`make setup`) is the root pyproject.toml. -->
    <build_type>ament_python</build_type>
  </export>
</package>
