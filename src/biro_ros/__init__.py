"""The ROS 2 glue every node shares: running a node as a process (`noderunner.run_node`), declared and
validated parameters (`params.declare`), and `/diagnostics` arrays (`diagnostics`).

It sits between `biro_core` and the node packages (biro_can_bridge, biro_elevation, biro_dynamics,
biro_mpc, biro_predictor) so that no node imports `biro_bringup`, the launcher layer above them.
"""
