# One physical effect of the live energy model (biro_core/effects.py catalog), by name.
# Power positive = drawn from the battery (a load); negative = returned (e.g. grade downhill, regen).
string name                         # the catalog's effect name: "rolling", "aero", "grade", ...
float64 power_w                     # its share of the modeled battery power now
float64 energy_j                    # its share of the modeled battery energy since the start
