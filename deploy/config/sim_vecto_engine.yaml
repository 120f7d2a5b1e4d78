# Simulator settings with VECTO's generic long-haul engine instead of the Cat 3126E
# (rpl eval --config deploy/config/sim_vecto_engine.yaml). Only the engine section differs from
# sim.yaml; the truck, gearbox and driver are the same. Units are in the names.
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
  # VECTO's generic 40t long-haul engine (12.73 l, 350 kW; data/PROVENANCE.md), read as
  # VECTO ships it: fleet_sim/README.md, "VECTO engine data".
  format: vecto              # grid (the project's CSVs, repaired) | vecto (.vmap/.vfld as they are)
  fuel_map: engine/vecto_generic_40t_long_haul_truck.vmap
  full_load: engine/vecto_generic_40t_long_haul_truck.vfld
  idle_rpm: 560              # "IdlingSpeed" of the .veng
  governed_rpm: 2100         # where the .vfld ends (VECTO does not run past it)
  fuel_density_g_per_l: 836  # VECTO's "Diesel CI" (Declaration/FuelTypes.csv)
  vecto_grid_rpm_step: 10    # resampling grid; error in fleet_sim/README.md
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
