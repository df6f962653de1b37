# Live energy balance: measured battery power against the model, 10 Hz.
std_msgs/Header header
float64 speed_mps
float64 distance_m
float64 measured_power_w            # battery terminal V*I, positive discharging
float64 modeled_power_w
float64 residual_power_w            # measured - modeled
float64 measured_energy_j
float64 modeled_energy_j
float64 measured_soc                # 0..1, as the car reports it (NaN if unknown)
float64 modeled_soc                 # 0..1
bool over_demand                    # the pack cannot deliver the modeled demand
string[] effect_names
float64[] effect_power_w
float64[] effect_energy_j
