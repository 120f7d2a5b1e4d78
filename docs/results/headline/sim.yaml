# Simulator settings (rpl eval --config deploy/config/sim.yaml). Every key is optional; these
# are the defaults. Units are in the names. See fleet_sim/README.md for the sources.
dt_s: 0.2
grade_profile: ""          # CSV position_m,grade_pct every vehicle drives; empty = fleet.grade_profiles
max_tail_s: 120
observation: eco_assist    # paper: s = [V_e, A_e, A_des, n_g]; eco_assist adds the radar's gap, closing speed, headway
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
  # Torque build-up (turbo lag): first-order lag of the full load, tau 0.6 s at or below
  # 1,600 rpm falling to 0.25 s at or above 2,000 rpm (VECTO's generic engines); 0 = no lag.
  torque_buildup_slow_s: 0.6
  torque_buildup_fast_s: 0.25
  torque_buildup_slow_rpm: 1600
  torque_buildup_fast_rpm: 2000
  vecto_grid_rpm_step: 10   # format vecto only: the grid a VECTO map is resampled onto
  vecto_grid_torque_step_nm: 5
transmission:
  gearbox: eaton_fuller_rtlo12610b
  final_drive_ratio: 0      # 0 = from transmission/final_drive.csv
  driveline_efficiency: 0.9
  shift_model: amt          # amt: traction interruption + TCU timers; ideal: instantaneous (the paper)
  traction_interruption_s: 1.0      # VECTO's AMT value
  min_time_between_shifts_s: 2.0    # TCU timers, start to start (VECTO's defaults)
  downshift_after_upshift_s: 6.0
  upshift_after_downshift_s: 6.0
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
  gear: fuel_optimal        # fuel_optimal (the paper's rule) | tcu (load-dependent schedule)
  model: nominal            # nominal: nominal truck, flat road + disturbance observer | true: ideal inversion
  observer_time_constant_s: 0.6
  shift_cost_g_per_s: 0.2
  tcu_upshift_rpm_low: 1150     # tcu: shift speeds at zero and full pedal
  tcu_upshift_rpm_high: 1900
  tcu_downshift_rpm_low: 850
  tcu_downshift_rpm_high: 1300
  tcu_upshift_reserve: 0.1
safety:
  arbitration: true         # driver braking / short TTC: the source's torque caps any request
  brake_threshold_mps2: -1.0
  ttc_limit_s: 4.0
  min_headway_s: 1.0        # corridor: max(gap_floor_m, min_headway_s*v) <= gap
  max_headway_s: 6.0        #   gap <= max(gap_cap_m, max_headway_s*v) (falling back by choice)
  gap_floor_m: 1.0
  gap_cap_m: 40.0
reward:
  tracking: hinge           # linear: eq. (2) | hinge: + w_accel_outside*((|e|-deadband)/dA_max)^2
  accel_deadband_mps2: 0.2
  w_accel_outside: 0.6
  w_accel: 0.05             # see fleet_sim/README.md, "The reward's operating point"
  w_torque: 0.05
  w_fuel: 1.0
  w_gear: 0.03
  w_power_reserve: 0.005
  w_corridor: 1.0           # per step outside the corridor
  w_collision: 100          # once; a collision ends the run
  accel_error_max_mps2: 2.0
fleet:
  mass_kg: [7000, 15000]    # [min, max] per-vehicle ranges; [] = the vehicle section's value
  rolling_resistance: [0.01275, 0.01725]
  drag_coefficient: [0.68, 0.92]
  grade_profiles: [flat, rolling, hilly]   # data/road/*.csv; vehicle i: (i / cycles) % 3
