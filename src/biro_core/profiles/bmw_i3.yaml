# BMW i3 (2014-2016, 60 Ah, 125 kW), for the real trips of the TUM dataset (Steinstraeter et al.,
# IEEE DataPort 2020, CC BY 4.0). Start: Argonne National Laboratory's coast-down targets
# (Downloadable Dynamometer Database: A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)^2 at a
# test weight of 1443 kg) and guesses for the drive train; calibrated with bench/study_real_data.py
# (docs/real-data.md: the steps, the commands, the errors on held-out trips).
# Road load since issue 12 (docs/roadload.md, bench/study_roadload.py): f0, f1, f2 measured by the motor-torque log
# at steady speed on the summer trips A01-A16 (roadload.fit_steady; σ by trip 44 N, 4.8 N·s/m, 0.116 N·s²/m²;
# Argonne's A, B, C are within 2σ each, the curve is 8 % below at 60 km/h, 24 % at 120 km/h) and cold_road_load's
# per_kelvin by the same log, winter against summer (0.0203 ± 0.0028 1/K); J and drive_map then re-fitted by
# `biro fit` on all 27 trips with those fixed. Held out (5-fold by trip): median |energy error| 4.7 → 3.2 %, p90
# 15.3 → 14.3 %, winter p90 6.2 → 4.9 %; in-sample on the 27 trips median -0.8 %, p90 |error| 13.5 %. The
# three lines below are the calibration before issue 12 (study_real_data.py), which set the structure.
# Issue 12.5 (docs/roadload.md §3, bench/study_i3_limits.py --battery): R_i against the cell temperature
# (battery_temp_c) from 1-s current steps, held out by trip; it moves the voltage, current and SOC, not the trip energy.
# cold_regen_limit was tried and is not in the model: held out it did not hold (its T_0 ran to its bound).
# Calibrated by `biro fit` on 27 rides (TripA01.csv, TripA02.csv, TripA03.csv, TripA04.csv, TripA05.csv, TripA06.csv, TripA07.csv, TripA08.csv, TripA09.csv, TripA10.csv, TripA11.csv, TripA12.csv, TripA13.csv, TripA14.csv, TripA15.csv, TripA16.csv, TripB02.csv, TripB03.csv, TripB05.csv, TripB06.csv, TripB11.csv, TripB13.csv, TripB16.csv, TripB17.csv, TripB18.csv, TripB19.csv, TripB20.csv).
# Fitted: inertia.rotating_mass_factor, road_load.f2_n_s2_per_m2, drive_map.c0_w, drive_map.c1_w_s_per_rad, drive_map.c2_w_per_nm2, drive_map.k_power, drive_map.idle_power_w, cold_road_load.per_kelvin.
# Energy error after the fit: median -1.97 %, p90 |error| 14.52 %.
name: bmw_i3
description: BMW i3 60 Ah (BEV, 125 kW), real-world road load, drive-train loss map, cold road load
vehicle:
  mass_kg: 1195.0
  crew_mass_kg: 80.0
  wheel_radius_m: 0.35
  top_speed_mps: 41.7
  max_wheel_force_n: 6900.0
  max_drive_power_w: 125000.0
  max_brake_force_n: 15000.0
  standstill_speed_mps: 0.05
  air_density_kg_m3: 1.2
battery:
  cells_in_series: 96
  capacity_ah: 60.0
  nominal_voltage_v: 360.0
  min_voltage_v: 259.0
  max_voltage_v: 403.0
  max_discharge_current_a: 450.0
  max_charge_current_a: 200.0
  ocv_cell_v:
    0.0: 3.3
    10.0: 3.55
    20.0: 3.62
    30.0: 3.67
    40.0: 3.72
    50.0: 3.77
    60.0: 3.84
    70.0: 3.92
    80.0: 4.0
    90.0: 4.08
    100.0: 4.17
model:
- inertia
- road_load
- grade
- drive_map
- battery_resistance
- regen
- cold_road_load
- battery_resistance_temp
effects:
  inertia:
    rotating_mass_factor: 1.22893  # biro fit, 27 trips, road load fixed (study_roadload.py)
  road_load:  # the motor-torque log at steady speed, summer trips (roadload.fit_steady; Argonne: 105, 6.6, 0.2604)
    f0_n: 188.5
    f1_n_s_per_m: 0.6823
    f2_n_s2_per_m2: 0.2291
  grade: {}
  drive_map:  # biro fit, 27 trips, road load and cold factor fixed (c0 at its bound 0: c1 and idle carry it)
    gear_ratio: 9.665
    c0_w: 0.0
    c1_w_s_per_rad: 1.21628
    c2_w_per_nm2: 0.101598
    k_power: 0.0751357
    idle_power_w: 433.048
  battery_resistance:  # at 25 °C; 1-s voltage steps of the 27 trips (fit.fit_resistance_temp; was a 0.1 Ω guess)
    r_i_ohm: 0.0710
  battery_resistance_temp:  # R_i(T) = R_i·exp(B·(1/T − 1/298.15 K)), B ± 15 K (E_a 25 kJ/mol), same steps; voltage only
    activation_k: 2977.0
    ref_temp_k: 298.15
  regen:
    max_force_n: 3500.0
    soc_limit: 0.95
  cold_road_load:  # the motor-torque log: winter (3-9 °C) against summer road load (roadload.cold_factor)
    per_kelvin: 0.0203
  # not in the model (road_load replaces rolling + aero): the car's numbers for biro coastdown and the road-load
  # study. BMW i3 frontal area 2.38 m² and c_W 0.29: BMW Group press kit "The BMW i3" (2013), technical data.
  aero:
    c_a: 0.29
    frontal_area_m2: 2.38
