# Energy and range prediction of the predictor node (contract §8), once a second of bus time while a route is given.
# SI: energies in J drawn from the battery (terminal V*I, positive discharging), distances in m.
# energy = predicted battery energy of the whole ride, the part driven included; p05/p95 its 5 % / 95 % quantiles.
std_msgs/Header header              # stamp = bus time of the newest /biro/energy sample the estimate uses
float64 fraction                    # share of the route distance driven, 0..1
float64 distance_m                  # driven along the route so far
float64 route_distance_m            # the route's length
float64 total_energy_j              # whole ride, predicted
float64 total_p05_j
float64 total_p95_j
float64 used_energy_j               # measured so far
float64 remaining_energy_j          # the rest of the route, predicted (total - used)
float64 remaining_p05_j
float64 remaining_p95_j
float64 range_m                     # how far the usable energy left goes at the predicted consumption; NaN if unknown
bool physics_only                   # no history: an assumed speed, no learned loads, a stated (uncalibrated) interval
