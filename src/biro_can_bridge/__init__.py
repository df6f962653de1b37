"""biro_can_bridge: the Biro DBC, the frame codec and the receiver (pure), plus the ROS node."""
