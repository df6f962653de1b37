"""Live energy model node: battery power measured vs modeled, SOC, energy by effect (ROS glue only)."""
