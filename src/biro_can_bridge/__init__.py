"""biro_can_bridge: the Biro's CAN buses, pure modules plus the ROS node.

`codec` (the DBC, range-checked), `timeouts`, `receiver` (live decoding and bus supervision), `logs`
(candump/ASC/BLF files -> frames), `telemetry` (frames -> contract telemetry; the CAN-log ride reader),
`synthesis` (a ride -> frames, the simulator's `--can`), `convert` (-> ROS message fields), `node`.
"""
