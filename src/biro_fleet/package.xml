<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biro_fleet</name>
  <version>0.1.0</version>
  <description>Fleet analysis on Dask (`biro fleet`): every ride diagnosed, each car's parameters tracked ride by ride, changes flagged, Parquet tables and an HTML report.</description>
  <maintainer email="biro@example.org">biro team</maintainer>
  <license>Apache-2.0</license>

  <export>
    <!-- Installed with the project's pyproject.toml (pip install -e .), not colcon. No ROS at run time. -->
    <build_type>ament_python</build_type>
  </export>
</package>
