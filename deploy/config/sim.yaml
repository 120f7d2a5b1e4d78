# Simulator settings (rpl eval --config deploy/config/sim.yaml). Every key is optional; these
# are the defaults. Units are in the names. See fleet_sim/README.md for the sources.
dt_s: 0.2
grade_profile: ""          # CSV position_m,grade_pct; empty = flat road
max_tail_s: 120
vehicle:
  mass_kg: 9070
  frontal_area_m2: 7.71
  drag_coefficient: 0.8
  rolling_resistance: 0.015
  wheel_radius_m: 0.498
  air_density_kg_m3: 1.225
  gravity_mps2: 9.81
  wheel_inertia_kg_m2: 40
  engine_inertia_kg_m2: 1.2
  max_brake_torque_nm: 45000
  max_road_speed_kmh: 105
engine:
  format: grid              # grid (these CSVs, repaired) | vecto (.vmap/.vfld; sim_vecto_engine.yaml)
  fuel_map: engine/cat3126e_fuel_map.csv
  full_load: engine/cat3126e_full_load.csv
  displacement_l: 7.2
  stroke_m: 0.127
  idle_rpm: 700
  governed_rpm: 2400
  clean_region_min_torque_nm: 101
  fmep_c0_kpa: 60
  fmep_c1_kpa_per_mps: 12
  fmep_c2_kpa_per_mps2: 0.4
  fuel_density_g_per_l: 839
  vecto_grid_rpm_step: 10   # format vecto only: the grid a VECTO map is resampled onto
  vecto_grid_torque_step_nm: 5
transmission:
  gearbox: eaton_fuller_rtlo12610b
  final_drive_ratio: 0      # 0 = from transmission/final_drive.csv
  driveline_efficiency: 0.9
driver:
  time_headway_s: 3.0
  min_gap_m: 2.0
  max_accel_mps2: 1.0
  comfortable_decel_mps2: 1.5
  accel_exponent: 4
  accel_limit_mps2: 2.0
lead:
  noise_amplitude_mps: 1.5
  noise_window_s: 60
source_policy:
  shift_cost_g_per_s: 0.2
reward:
  w_accel: 4.0            # see fleet_sim/README.md, "Reward weights"
  w_torque: 0.05
  w_fuel: 0.5
  w_gear: 0.03
  w_power_reserve: 0.005
  accel_error_max_mps2: 2.0
fleet:
  mass_kg: []               # [min, max] per-vehicle range for batched fleets; [] = mass_kg
  rolling_resistance: []
  drag_coefficient: []
