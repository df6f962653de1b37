"""colcon (ament_python) build of biro_fleet: everything is declared in setup.cfg.

The project's own install is the root pyproject.toml (`make setup`); this file is for a ROS 2
workspace (`colcon build`), and is not used by it."""

from setuptools import setup

setup()
