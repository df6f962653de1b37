# BMW i3 (2014-2016, 60 Ah, 125 kW), for the real trips of the TUM dataset (Steinstraeter et al.,
# IEEE DataPort 2020, CC BY 4.0). Road load: Argonne National Laboratory's coast-down targets
# (Downloadable Dynamometer Database: A = 105.0 N, B = 6.600 N/(m/s), C = 0.2604 N/(m/s)^2 at a
# test weight of 1443 kg). Drive-train efficiencies and idle power are starting values; `biro fit`
# calibrates them on rides (see docs/real-data.md for the calibrated profile and how it was made).
name: bmw_i3
description: BMW i3 60 Ah (BEV, 125 kW), coast-down road load (Argonne), constant drive-train efficiency
vehicle:
  mass_kg: 1195               # DIN curb weight without driver (BMW, i3 60 Ah)
  crew_mass_kg: 80
  wheel_radius_m: 0.35        # 155/70 R19
  top_speed_mps: 41.7         # 150 km/h
  max_wheel_force_n: 6900     # 250 N·m x 9.665 / 0.35 m
  max_drive_power_w: 125000
  max_brake_force_n: 15000
  standstill_speed_mps: 0.05
  air_density_kg_m3: 1.2
battery:
  cells_in_series: 96
  capacity_ah: 60
  nominal_voltage_v: 360      # 21.6 kWh gross
  min_voltage_v: 259
  max_voltage_v: 403
  max_discharge_current_a: 450
  max_charge_current_a: 200
  ocv_cell_v: {0: 3.30, 10: 3.55, 20: 3.62, 30: 3.67, 40: 3.72, 50: 3.77, 60: 3.84, 70: 3.92, 80: 4.00, 90: 4.08, 100: 4.17}  # typical NMC (assumption)
model: [inertia, road_load, grade, drive_efficiency, battery_resistance, regen]
effects:
  inertia: {rotating_mass_factor: 1.05}
  road_load: {f0_n: 105.0, f1_n_s_per_m: 6.6, f2_n_s2_per_m2: 0.2604}
  drive_efficiency: {eta_drive: 0.88, eta_regen: 0.80, idle_power_w: 300}
  battery_resistance: {r_i_ohm: 0.1}
  regen: {max_force_n: 3500, soc_limit: 0.95}
