# The Estrima Biro, reference parameters of contract §2 (paper values where it gives them,
# the rest stated assumptions). SI units; SOC keys of the OCV table in % (an edge unit).
name: biro
description: Estrima Biro, 2 x 2 kW rear hub motors, 12S LiPo "Lithium Maxi" 44.4 V 111 Ah
vehicle:
  mass_kg: 369                # without crew, paper 3.5
  crew_mass_kg: 80            # default crew (driver), paper 3.5/3.6; a ride's metadata overrides it
  wheel_radius_m: 0.2526      # paper Table 2 (M / F)
  top_speed_mps: 12.5         # 45 km/h, paper 3
  max_wheel_force_n: 760      # peak at the wheels, paper Table 2
  max_drive_power_w: 4000     # 2 x 2 kW, paper 3
  max_brake_force_n: 4000     # friction + regen at full brake pedal (assumption, ~0.9 g)
  standstill_speed_mps: 0.05  # below this the brakes hold the car (contract §2)
  air_density_kg_m3: 1.2      # when pressure and temperature are unknown
battery:
  cells_in_series: 12
  capacity_ah: 111
  nominal_voltage_v: 44.4     # 4.93 kWh
  min_voltage_v: 36.0
  max_voltage_v: 50.4
  max_discharge_current_a: 150   # assumption: above Table 2's 120 A peak
  max_charge_current_a: 60       # assumption: regen at 400 N and 12.5 m/s is ~5 kW / 48 V
  ocv_cell_v: {0: 3.00, 10: 3.45, 20: 3.60, 30: 3.68, 40: 3.74, 50: 3.79, 60: 3.85, 70: 3.92, 80: 4.00, 90: 4.09, 100: 4.20}
model: [inertia, rolling, aero, grade, motor_losses, battery_resistance, regen]
effects:
  inertia: {rotating_mass_factor: 1.07}   # paper 2.3, "about 7 %"
  rolling: {c_r: 0.032}                   # paper Table 1, 300 kPa
  aero: {c_a: 0.46, frontal_area_m2: 1.3} # paper Table 1; area assumed (1.03 m x 1.58 m, rounded)
  motor_losses: {c1_w_s_per_rad: 10.0, c2_w_per_nm2: 0.0311}  # fitted to paper Table 2
  battery_resistance: {r_i_ohm: 0.019}    # fitted to paper Table 2
  regen: {max_force_n: 400, soc_limit: 0.85}  # paper 2.3, 3 (force limit assumed)
