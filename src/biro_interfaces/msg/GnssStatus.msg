# GNSS quality and track, 1 Hz (the position itself is in sensor_msgs/NavSatFix).
std_msgs/Header header
float64 pdop
float64 course_rad                  # 0 = north, clockwise
float64 ground_speed_mps
uint8 satellites
