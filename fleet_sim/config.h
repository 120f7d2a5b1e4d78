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
  // q_c of J = fuel rate + q_c*|u_g|, in g/s per gear change.
  double shift_cost_g_per_s = 0.2;
};

struct RewardConfig {
  // Weights of eq. (2). Each term is normalised to [0, 1] before weighting.
  // Chosen so that what the reward prefers is what saves fuel in this model (fleet_sim/README.md).
  double w_accel = 4.0;
  double w_torque = 0.05;
  double w_fuel = 0.5;
  double w_gear = 0.03;
  double w_power_reserve = 0.005;
  // Delta A_max of eq. (2).
  double accel_error_max_mps2 = 2.0;
};

// Ranges for the per-vehicle parameters of a batched fleet; each vehicle draws uniformly
// within [min, max]. Equal bounds (the default) keep the Table 1 value.
struct FleetVariationConfig {
  std::vector<double> mass_kg;             // [min, max]; empty = vehicle.mass_kg
  std::vector<double> rolling_resistance;  // [min, max]; empty = vehicle.rolling_resistance
  std::vector<double> drag_coefficient;    // [min, max]; empty = vehicle.drag_coefficient
};

struct SimConfig {
  double dt_s = 0.2;  // Table 1.
  // Optional road grade profile (columns position_m,grade_pct); empty = flat road.
  std::string grade_profile;
  // Seconds a run may go on after the lead's trace ends, for the truck to come to rest.
  double max_tail_s = 120.0;
  VehicleConfig vehicle;
  EngineConfig engine;
  TransmissionConfig transmission;
  DriverConfig driver;
  LeadConfig lead;
  SourcePolicyConfig source_policy;
  RewardConfig reward;
  FleetVariationConfig fleet;

  // OK, or InvalidArgument naming the first field out of range and its value.
  absl::Status Validate() const;
};

// Reads the SimConfig fields found under `section` (other fields keep their defaults).
void ReadSimConfig(YamlSection section, SimConfig* config);

// Loads a YAML file holding a SimConfig at its top level (unknown keys rejected) and validates
// it. Errors name the file, the line and the field.
absl::StatusOr<SimConfig> LoadSimConfig(const std::string& path);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_CONFIG_H_
