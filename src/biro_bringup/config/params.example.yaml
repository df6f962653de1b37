# Example for `biro launch --params FILE` (on the car: /etc/biro/params.yaml).
# ROS parameters here are applied to the nodes after their own files, so these win.
recorder:
  ros__parameters:
    park_time_s: 300.0           # a 5 min stop ends the ride
# Optional: overrides of the launch YAML (config/graph.yaml), same sections.
biro_launch:
  ros:
    discovery_range: LOCALHOST   # SUBNET: visible to a laptop on the car's network, on purpose only
  restart:
    max_restarts: 5
