# Fused altitude and road slope, >= 10 Hz.
# Bits of `sources`: which sources were fused within source_window_s (biro_elevation.step SRC_*).
uint8 SOURCE_BAROMETER=1
uint8 SOURCE_DEM=2
uint8 SOURCE_GNSS=4                 # GNSS altitude
uint8 SOURCE_PROFILE=8              # an outside elevation profile (GPX)
uint8 SOURCE_ACCELEROMETER=16       # never set live (ride files only); reserved
std_msgs/Header header
float64 distance_m                  # along the track since start
float64 altitude_m
float64 altitude_std_m
float64 slope                       # rise over run along travel, positive uphill
float64 slope_std
uint8 sources                       # bitmask of the SOURCE_* constants above
