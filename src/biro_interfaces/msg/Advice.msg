# Eco-driving advice of the mpc node (contract §7), published at >= 5 Hz of bus time while a route is given.
# SI units: speeds m/s >= 0 along travel, acceleration m/s^2 positive speeding up, energy Wh.
std_msgs/Header header
string mode                         # "eco" or "track"
float64 distance_m                  # where the car is along the route
float64 reference_speed_mps         # what the route asks for here (speed limits, stops)
float64 advised_speed_mps           # the plan's speed one step ahead
float64 advised_accel_mps2          # the plan's acceleration now
float64 horizon_dt_s                # step of the horizon below
float64[] horizon_speed_mps         # advised speeds over the horizon, from now (first = measured speed)
float64 expected_saving_wh          # cell energy of the reference minus the plan's, over the horizon
float64 solve_ms                    # the controller's wall time for this advice
bool fallback                       # the solver failed or overran: this is the last plan shifted
