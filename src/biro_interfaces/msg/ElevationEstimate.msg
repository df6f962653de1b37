# Fused altitude and road slope, >= 10 Hz.
std_msgs/Header header
float64 distance_m                  # along the track since start
float64 altitude_m
float64 altitude_std_m
float64 slope                       # rise over run along travel, positive uphill
float64 slope_std
uint8 sources                       # bitmask: 1 barometer, 2 DEM, 4 GNSS altitude, 8 outside profile
