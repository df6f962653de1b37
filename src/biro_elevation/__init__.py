"""Road altitude and slope for the Biro: DEM tiles, barometer, GNSS, outside profiles, Kalman fusion.

Everything here is plain Python/numpy except `node.py` (the rclpy glue). Modules: `dem` (tiles),
`sources` (barometer, GNSS gating, GPX profiles), `fusion` (`fuse_ride`), `plot`, `cli`, `node`.
Nothing is imported here so that `biro dem` stays fast.
"""
