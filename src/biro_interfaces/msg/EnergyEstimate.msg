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
EffectEnergy[] effects              # per effect, by name (plot e.g. effects[:]{name=="aero"}.power_w)
# DEPRECATED, kept for one release (removed after 0.2) so existing bags and tools still read:
# the same per-effect numbers as parallel arrays (index i of each = effects[i]).
string[] effect_names
float64[] effect_power_w
float64[] effect_energy_j
