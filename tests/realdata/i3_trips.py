"""The TUM trips and the calibration start shared by the real-data tests (as bench/study_real_data.py)."""

SUMMER = [f"TripA{i:02d}" for i in range(1, 17)]
WINTER = [f"TripB{i:02d}" for i in (2, 3, 5, 6, 11, 13, 16, 17, 18, 19, 20)]
# the start of the calibration (as bench/study_real_data.py): Argonne's coast-down A, B, C for the 2014 i3
# (README of the shared data) and guesses for the drive train
START_EFFECTS = {
    "inertia": {"rotating_mass_factor": 1.05},
    "road_load": {"f0_n": 105.0, "f1_n_s_per_m": 6.6, "f2_n_s2_per_m2": 0.2604},
    "drive_map": {"gear_ratio": 9.665, "c0_w": 0.0, "c1_w_s_per_rad": 0.0, "c2_w_per_nm2": 0.05, "k_power": 0.05,
                  "idle_power_w": 300.0},
    "battery_resistance": {"r_i_ohm": 0.1},
    "regen": {"max_force_n": 3500.0, "soc_limit": 0.95},
}
START_MODEL = ["inertia", "road_load", "grade", "drive_map", "battery_resistance", "regen"]
FREE_SUMMER = ["inertia.rotating_mass_factor", "road_load.f2_n_s2_per_m2", "drive_map"]

