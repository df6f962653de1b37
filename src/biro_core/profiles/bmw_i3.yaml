# BMW i3 (2014-2016, 60 Ah, 125 kW), for the real trips of the TUM dataset (Steinstraeter et al.,
# IEEE DataPort 2020, CC BY 4.0). Start: Argonne National Laboratory's coast-down targets
# (Downloadable Dynamometer Database: A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)^2 at a
# test weight of 1443 kg) and guesses for the drive train; calibrated with bench/study_real_data.py
# (docs/real-data.md: the steps, the commands, the errors on held-out trips).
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
effects:
  inertia:
    rotating_mass_factor: 1.230671
  road_load:
    f0_n: 105.0
    f1_n_s_per_m: 6.6
    f2_n_s2_per_m2: 0.179368
  grade: {}
  drive_map:
    gear_ratio: 9.665
    c0_w: 313.532792
    c1_w_s_per_rad: 0.0
    c2_w_per_nm2: 0.138842
    k_power: 0.062581
    idle_power_w: 588.341787
  battery_resistance:
    r_i_ohm: 0.1
  regen:
    max_force_n: 3500.0
    soc_limit: 0.95
  cold_road_load:
    per_kelvin: 0.014808
  # not in the model (road_load replaces rolling + aero): the car's numbers for biro coastdown and the road-load
  # study. BMW i3 frontal area 2.38 m² and c_W 0.29: BMW Group press kit "The BMW i3" (2013), technical data.
  aero:
    c_a: 0.29
    frontal_area_m2: 2.38
