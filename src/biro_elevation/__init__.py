"""Road altitude and slope for the Biro: DEM tiles, barometer, GNSS, outside profiles, Kalman fusion.

Everything here is plain Python/numpy except `node.py` (the rclpy glue). Modules: `dem` (tiles),
`sources` (barometer and GNSS checks, GPX profiles), `step` (the Kalman filter and `FusionStep`, the
per-sample step of both paths), `fusion` (`fuse_ride`, offline), `online` (the node's core), `plot`,
`virtual`, `cli`, `node`.
Nothing is imported here so that `biro dem` stays fast.
"""
