// Settings of the simulated truck, its driver, the lead vehicle and the reward.
// Defaults are the paper's Table 1 where it gives a value and documented choices where it is
// silent (see fleet_sim/README.md). Loaded from YAML with unknown keys rejected.
#ifndef RPL_FLEET_SIM_CONFIG_H_
#define RPL_FLEET_SIM_CONFIG_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/yaml_config.h"

namespace rpl::fleet_sim {

struct VehicleConfig {
  double mass_kg = 9070.0;            // Table 1.
  double frontal_area_m2 = 7.71;      // Table 1.
  double drag_coefficient = 0.8;      // Table 1.
  double rolling_resistance = 0.015;  // Table 1 (C_r).
  double wheel_radius_m = 0.498;      // Table 1.
  double air_density_kg_m3 = 1.225;   // ISA sea level, 15 degC.
  double gravity_mps2 = 9.81;
  // Rotating inertia folded into the effective mass: all wheels and axles together, and the
  // engine with flywheel and gearbox input (reflected through the overall ratio when the
  // clutch is engaged).
  double wheel_inertia_kg_m2 = 40.0;
  double engine_inertia_kg_m2 = 1.2;
  // Largest service-brake torque at the wheels, all axles together.
  double max_brake_torque_nm = 45000.0;
  // Road-speed governor of the truck: the driver model's desired speed and the cap applied
  // to the heavy-duty WLTC.
  double max_road_speed_kmh = 105.0;
};

struct EngineConfig {
  // How fuel_map and full_load are written: "grid" (the project's CSVs: rpm,torque_nm,
  // fuel_g_per_s on a full rectangular grid, and rpm,max_torque_nm[,...]; repaired as
  // fleet_sim/engine.h describes) or "vecto" (VECTO's .vmap scattered points in g/h and .vfld
  // full-load and motoring curve, used as they are; fleet_sim/vecto_engine.h). Under "vecto"
  // displacement_l, stroke_m, clean_region_min_torque_nm and the fmep_* settings are unused.
  std::string format = "grid";
  std::string fuel_map = "engine/cat3126e_fuel_map.csv";
  std::string full_load = "engine/cat3126e_full_load.csv";
  double displacement_l = 7.2;
  double stroke_m = 0.127;  // Cat 3126E: 110 mm bore x 127 mm stroke.
  double idle_rpm = 700.0;
  double governed_rpm = 2400.0;
  // Torque below which the map is replaced (the clean region starts here).
  double clean_region_min_torque_nm = 101.0;
  // Motoring (friction + pumping) mean effective pressure, FMEP = c0 + c1*Sp + c2*Sp^2 with
  // Sp the mean piston speed in m/s (Chen-Flynn form without the peak-pressure term).
  double fmep_c0_kpa = 60.0;
  double fmep_c1_kpa_per_mps = 12.0;
  double fmep_c2_kpa_per_mps2 = 0.4;
  // Fuel density of the map's source (ADVISOR FC_CI205cat3126_emis.m). VECTO's reference
  // diesel ("Diesel CI", VectoCore/Resources/Declaration/FuelTypes.csv) is 836 g/l.
  double fuel_density_g_per_l = 839.0;
  // Torque build-up (turbocharger lag), a first-order lag of the full-load torque behind the
  // torque the engine gave one step before: time constant slow_s at or below slow_rpm falling
  // linearly to fast_s at or above fast_rpm (VECTO's generic engine data). 0 s: no lag.
  double torque_buildup_slow_s = 0.6;
  double torque_buildup_fast_s = 0.25;
  double torque_buildup_slow_rpm = 1600.0;
  double torque_buildup_fast_rpm = 2000.0;
  // Steps of the uniform grid a VECTO map is resampled onto (format "vecto" only).
  double vecto_grid_rpm_step = 10.0;
  double vecto_grid_torque_step_nm = 5.0;
};

struct TransmissionConfig {
  // A gearbox file (columns gear,ratio); a bare name is looked up in data/transmission/.
  std::string gearbox = "transmission/eaton_fuller_rtlo12610b.csv";
  // Final-drive ratio; 0 means "take it from transmission/final_drive.csv for this gearbox".
  double final_drive_ratio = 0.0;
  double driveline_efficiency = 0.90;
  // Shift dynamics: "amt" (an automated manual transmission: traction interruption while the
  // clutch is open, TCU timers) or "ideal" (the paper's instantaneous shifts).
  std::string shift_model = "amt";
  // Clutch open, no engine torque at the wheels (VECTO's AMT default, 1 s).
  double traction_interruption_s = 1.0;
  // TCU timers, from the start of one shift to the start of the next (VECTO's defaults).
  double min_time_between_shifts_s = 2.0;
  double downshift_after_upshift_s = 6.0;
  double upshift_after_downshift_s = 6.0;
};

struct DriverConfig {
  // Intelligent Driver Model, truck parameters (Treiber & Kesting 2013) with Table 1's headway.
  double time_headway_s = 3.0;
  double min_gap_m = 2.0;
  double max_accel_mps2 = 1.0;
  double comfortable_decel_mps2 = 1.5;
  double accel_exponent = 4.0;
  // |A_des| <= A_max (Table 1).
  double accel_limit_mps2 = 2.0;
};

struct LeadConfig {
  // Lead-vehicle speed noise: every window one offset drawn uniformly from
  // [-amplitude, +amplitude] is added to the cycle speed while the cycle is moving (result
  // clipped at 0). Applied only when a run asks for noise.
  double noise_amplitude_mps = 1.5;
  double noise_window_s = 60.0;
};

struct SourcePolicyConfig {
  // Gear choice: "fuel_optimal" (the paper's J = fuel rate + q_c*|u_g| over {-1, 0, +1}) or
  // "tcu" (a load-dependent shift schedule calibrated on the nominal truck).
  std::string gear = "fuel_optimal";
  // Torque: "nominal" inverts eq. (6) with the nominal truck on a flat road and closes the loop
  // on the measured acceleration (a disturbance observer); "true" is the paper's ideal
  // inversion with the truck's own parameters and the grade.
  std::string model = "nominal";
  // Time constant of the disturbance observer's low-pass filter (model: nominal).
  double observer_time_constant_s = 0.6;
  // q_c of J = fuel rate + q_c*|u_g|, in g/s per gear change.
  double shift_cost_g_per_s = 0.2;
  // The tcu schedule: shift engine speeds at zero and at full pedal (linear between), and the
  // torque reserve an upshift must leave in the new gear.
  double tcu_upshift_rpm_low = 1150.0;
  double tcu_upshift_rpm_high = 1900.0;
  double tcu_downshift_rpm_low = 850.0;
  double tcu_downshift_rpm_high = 1300.0;
  double tcu_upshift_reserve = 0.1;
};

// The plant's arbitration between the driver and any policy, and the headway corridor a
// policy must keep the truck in (counted, and priced in the reward).
struct SafetyConfig {
  // When the driver brakes harder than this, or time-to-collision falls below ttc_limit_s, the
  // source's torque is an upper bound on the request: a policy may add braking, never remove it.
  bool arbitration = true;
  double brake_threshold_mps2 = -1.0;
  double ttc_limit_s = 4.0;
  // Headway corridor: gap >= max(gap_floor_m, min_headway_s * v) and
  // gap <= max(gap_cap_m, max_headway_s * v).
  double min_headway_s = 1.0;
  double max_headway_s = 6.0;
  double gap_floor_m = 1.0;
  double gap_cap_m = 40.0;
};

struct RewardConfig {
  // Tracking term: "linear" is eq. (2)'s w_accel*|e|/dA_max; "hinge" adds
  // w_accel_outside*((|e| - accel_deadband_mps2)/dA_max)^2 above the dead band: cheap inside
  // the tracking budget, steep outside it. The defaults rank the headroom probes as
  // fleet_sim/README.md, "The reward's operating point", describes (RewardOrderTest).
  std::string tracking = "hinge";
  double accel_deadband_mps2 = 0.2;
  double w_accel_outside = 0.6;
  // Per step outside the headway corridor, and once for a collision (which ends the run).
  double w_corridor = 1.0;
  double w_collision = 100.0;
  // Weights of eq. (2). Each term is normalised to [0, 1] before weighting. The paper's
  // setting (PaperSimConfig, deploy/config/sim_paper.yaml) keeps this project's first choice,
  // 4 / 0.05 / 0.5 / 0.03 / 0.005 with linear tracking.
  double w_accel = 0.05;
  double w_torque = 0.05;
  double w_fuel = 1.0;
  double w_gear = 0.03;
  double w_power_reserve = 0.005;
  // Delta A_max of eq. (2).
  double accel_error_max_mps2 = 2.0;
};

// Ranges for the per-vehicle parameters of a batched fleet; each vehicle draws uniformly
// within [min, max]. Equal bounds (the default) keep the Table 1 value.
struct FleetVariationConfig {
  // The defaults are a fleet the source does not know: 7-15 t total mass (an empty to a
  // loaded medium-duty truck), C_r and C_d within +-15 % of Table 1.
  std::vector<double> mass_kg = {7000.0, 15000.0};  // [min, max]; empty = vehicle.mass_kg
  std::vector<double> rolling_resistance = {0.01275, 0.01725};  // empty = vehicle's
  std::vector<double> drag_coefficient = {0.68, 0.92};          // empty = vehicle's
  // Route grade profiles (unless grade_profile is set); vehicle i drives profile
  // (i / number of cycles) % size. A bare name is data/road/NAME.csv (rolling, hilly), "flat"
  // needs no file; anything else is a path. Empty: a flat road.
  std::vector<std::string> grade_profiles = {"flat", "rolling", "hilly"};
};

struct SimConfig {
  double dt_s = 0.2;  // Table 1.
  // A road grade profile (columns position_m,grade_pct) every vehicle drives; when empty, the
  // vehicles drive fleet.grade_profiles.
  std::string grade_profile;
  // The agents' state: "paper" is s = [V_e, A_e, A_des, n_g]; "eco_assist" adds the radar's
  // gap, closing speed and time headway.
  std::string observation = "eco_assist";
  // Seconds a run may go on after the lead's trace ends, for the truck to come to rest.
  double max_tail_s = 120.0;
  VehicleConfig vehicle;
  EngineConfig engine;
  TransmissionConfig transmission;
  DriverConfig driver;
  LeadConfig lead;
  SourcePolicyConfig source_policy;
  SafetyConfig safety;
  RewardConfig reward;
  FleetVariationConfig fleet;

  // OK, or InvalidArgument naming the first field out of range and its value.
  absl::Status Validate() const;
};

// The paper's setting, as deploy/config/sim_paper.yaml writes it: ideal shifts, no torque lag,
// the ideal inversion, the paper's observation, one Table 1 truck on a flat road, eq. (2)'s
// linear reward, no arbitration.
SimConfig PaperSimConfig();

// Reads the SimConfig fields found under `section` (other fields keep their defaults).
void ReadSimConfig(YamlSection section, SimConfig* config);

// Loads a YAML file holding a SimConfig at its top level (unknown keys rejected) and validates
// it. Errors name the file, the line and the field.
absl::StatusOr<SimConfig> LoadSimConfig(const std::string& path);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_CONFIG_H_
