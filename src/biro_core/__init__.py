"""Physics core of the Biro energy model: plain Python, no ROS inside."""

__version__ = "0.1.0"
