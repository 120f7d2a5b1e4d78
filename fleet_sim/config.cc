#include "fleet_sim/config.h"

#include <algorithm>
#include <cmath>
#include <initializer_list>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {
namespace {

// Collects the first range violation.
class Checker {
 public:
  void Positive(const char* field, double v) {
    if (!(v > 0.0) || !std::isfinite(v)) Fail(field, v, "must be > 0");
  }
  void NonNegative(const char* field, double v) {
    if (!(v >= 0.0) || !std::isfinite(v)) Fail(field, v, "must be >= 0");
  }
  void Range(const char* field, double v, double lo, double hi) {
    if (!(v >= lo && v <= hi)) Fail(field, v, absl::StrCat("must be in [", lo, ", ", hi, "]"));
  }
  void Interval(const char* field, const std::vector<double>& v, double lo, double hi) {
    if (v.empty()) return;
    if (v.size() != 2 || !(v[0] <= v[1]) || !(v[0] >= lo) || !(v[1] <= hi)) {
      Fail(field, v.empty() ? 0.0 : v[0],
           absl::StrCat("must be a list [min, max] with ", lo, " <= min <= max <= ", hi));
    }
  }
  void OneOf(const char* field, const std::string& v, std::initializer_list<const char*> names) {
    for (const char* n : names) {
      if (v == n) return;
    }
    std::string list;
    for (const char* n : names) absl::StrAppend(&list, list.empty() ? "" : ", ", n);
    FailText(field, absl::StrCat("'", v, "' must be one of ", list));
  }
  void FailText(const char* field, const std::string& what) {
    if (error_.empty()) error_ = absl::StrCat(field, " ", what);
  }
  void Fail(const char* field, double v, const std::string& what) {
    if (error_.empty()) error_ = absl::StrCat(field, " (", v, ") ", what);
  }
  absl::Status status() const {
    return error_.empty() ? absl::OkStatus() : absl::InvalidArgumentError(error_);
  }

 private:
  std::string error_;
};

}  // namespace

absl::Status SimConfig::Validate() const {
  Checker c;
  c.Range("dt_s", dt_s, 0.01, 1.0);
  c.NonNegative("max_tail_s", max_tail_s);
  c.Positive("vehicle.mass_kg", vehicle.mass_kg);
  c.Positive("vehicle.frontal_area_m2", vehicle.frontal_area_m2);
  c.NonNegative("vehicle.drag_coefficient", vehicle.drag_coefficient);
  c.Range("vehicle.rolling_resistance", vehicle.rolling_resistance, 0.0, 0.2);
  c.Positive("vehicle.wheel_radius_m", vehicle.wheel_radius_m);
  c.Positive("vehicle.air_density_kg_m3", vehicle.air_density_kg_m3);
  c.Positive("vehicle.gravity_mps2", vehicle.gravity_mps2);
  c.NonNegative("vehicle.wheel_inertia_kg_m2", vehicle.wheel_inertia_kg_m2);
  c.NonNegative("vehicle.engine_inertia_kg_m2", vehicle.engine_inertia_kg_m2);
  c.Positive("vehicle.max_brake_torque_nm", vehicle.max_brake_torque_nm);
  c.Range("vehicle.max_road_speed_kmh", vehicle.max_road_speed_kmh, 10.0, 200.0);
  c.Positive("engine.displacement_l", engine.displacement_l);
  c.Positive("engine.stroke_m", engine.stroke_m);
  c.Positive("engine.idle_rpm", engine.idle_rpm);
  if (!(engine.governed_rpm > engine.idle_rpm)) {
    c.Fail("engine.governed_rpm", engine.governed_rpm, "must be > engine.idle_rpm");
  }
  c.Positive("engine.clean_region_min_torque_nm", engine.clean_region_min_torque_nm);
  c.NonNegative("engine.fmep_c0_kpa", engine.fmep_c0_kpa);
  c.NonNegative("engine.fmep_c1_kpa_per_mps", engine.fmep_c1_kpa_per_mps);
  c.NonNegative("engine.fmep_c2_kpa_per_mps2", engine.fmep_c2_kpa_per_mps2);
  c.Positive("engine.fuel_density_g_per_l", engine.fuel_density_g_per_l);
  c.OneOf("engine.format", engine.format, {"grid", "vecto"});
  c.Range("engine.vecto_grid_rpm_step", engine.vecto_grid_rpm_step, 0.1, 500.0);
  c.Range("engine.vecto_grid_torque_step_nm", engine.vecto_grid_torque_step_nm, 0.1, 500.0);
  c.NonNegative("transmission.final_drive_ratio", transmission.final_drive_ratio);
  c.Range("transmission.driveline_efficiency", transmission.driveline_efficiency, 0.5, 1.0);
  c.Positive("driver.time_headway_s", driver.time_headway_s);
  c.Positive("driver.min_gap_m", driver.min_gap_m);
  c.Positive("driver.max_accel_mps2", driver.max_accel_mps2);
  c.Positive("driver.comfortable_decel_mps2", driver.comfortable_decel_mps2);
  c.Range("driver.accel_exponent", driver.accel_exponent, 1.0, 10.0);
  c.Positive("driver.accel_limit_mps2", driver.accel_limit_mps2);
  c.NonNegative("lead.noise_amplitude_mps", lead.noise_amplitude_mps);
  c.Positive("lead.noise_window_s", lead.noise_window_s);
  c.NonNegative("source_policy.shift_cost_g_per_s", source_policy.shift_cost_g_per_s);
  c.OneOf("observation", observation, {"paper", "eco_assist"});
  c.OneOf("transmission.shift_model", transmission.shift_model, {"amt", "ideal"});
  c.Range("transmission.traction_interruption_s", transmission.traction_interruption_s, 0.0, 2.0);
  c.Range("transmission.min_time_between_shifts_s", transmission.min_time_between_shifts_s, 0.0,
          30.0);
  c.Range("transmission.downshift_after_upshift_s", transmission.downshift_after_upshift_s, 0.0,
          60.0);
  c.Range("transmission.upshift_after_downshift_s", transmission.upshift_after_downshift_s, 0.0,
          60.0);
  c.Range("engine.torque_buildup_slow_s", engine.torque_buildup_slow_s, 0.0, 5.0);
  c.Range("engine.torque_buildup_fast_s", engine.torque_buildup_fast_s, 0.0, 5.0);
  c.Positive("engine.torque_buildup_slow_rpm", engine.torque_buildup_slow_rpm);
  if (!(engine.torque_buildup_fast_rpm > engine.torque_buildup_slow_rpm)) {
    c.Fail("engine.torque_buildup_fast_rpm", engine.torque_buildup_fast_rpm,
           "must be > engine.torque_buildup_slow_rpm");
  }
  c.OneOf("source_policy.gear", source_policy.gear, {"fuel_optimal", "tcu"});
  c.OneOf("source_policy.model", source_policy.model, {"nominal", "true"});
  c.Range("source_policy.observer_time_constant_s", source_policy.observer_time_constant_s, 0.0,
          60.0);
  c.Positive("source_policy.tcu_upshift_rpm_low", source_policy.tcu_upshift_rpm_low);
  if (!(source_policy.tcu_upshift_rpm_high >= source_policy.tcu_upshift_rpm_low)) {
    c.Fail("source_policy.tcu_upshift_rpm_high", source_policy.tcu_upshift_rpm_high,
           "must be >= source_policy.tcu_upshift_rpm_low");
  }
  if (!(source_policy.tcu_downshift_rpm_high >= source_policy.tcu_downshift_rpm_low)) {
    c.Fail("source_policy.tcu_downshift_rpm_high", source_policy.tcu_downshift_rpm_high,
           "must be >= source_policy.tcu_downshift_rpm_low");
  }
  if (!(source_policy.tcu_downshift_rpm_low < source_policy.tcu_upshift_rpm_low)) {
    c.Fail("source_policy.tcu_downshift_rpm_low", source_policy.tcu_downshift_rpm_low,
           "must be < source_policy.tcu_upshift_rpm_low");
  }
  c.Range("source_policy.tcu_upshift_reserve", source_policy.tcu_upshift_reserve, 0.0, 0.9);
  c.Range("safety.brake_threshold_mps2", safety.brake_threshold_mps2, -10.0, 0.0);
  c.NonNegative("safety.ttc_limit_s", safety.ttc_limit_s);
  c.NonNegative("safety.min_headway_s", safety.min_headway_s);
  if (!(safety.max_headway_s > safety.min_headway_s)) {
    c.Fail("safety.max_headway_s", safety.max_headway_s, "must be > safety.min_headway_s");
  }
  c.NonNegative("safety.gap_floor_m", safety.gap_floor_m);
  if (!(safety.gap_cap_m > safety.gap_floor_m)) {
    c.Fail("safety.gap_cap_m", safety.gap_cap_m, "must be > safety.gap_floor_m");
  }
  c.OneOf("reward.tracking", reward.tracking, {"linear", "hinge"});
  c.NonNegative("reward.accel_deadband_mps2", reward.accel_deadband_mps2);
  c.NonNegative("reward.w_accel_outside", reward.w_accel_outside);
  c.NonNegative("reward.w_corridor", reward.w_corridor);
  c.NonNegative("reward.w_collision", reward.w_collision);
  for (const std::string& g : fleet.grade_profiles) {
    if (g.empty()) c.FailText("fleet.grade_profiles", "an empty name");
  }
  c.NonNegative("reward.w_accel", reward.w_accel);
  c.NonNegative("reward.w_torque", reward.w_torque);
  c.NonNegative("reward.w_fuel", reward.w_fuel);
  c.NonNegative("reward.w_gear", reward.w_gear);
  c.NonNegative("reward.w_power_reserve", reward.w_power_reserve);
  c.Positive("reward.accel_error_max_mps2", reward.accel_error_max_mps2);
  c.Interval("fleet.mass_kg", fleet.mass_kg, 1000.0, 60000.0);
  c.Interval("fleet.rolling_resistance", fleet.rolling_resistance, 0.0, 0.2);
  c.Interval("fleet.drag_coefficient", fleet.drag_coefficient, 0.0, 3.0);
  return c.status();
}

SimConfig PaperSimConfig() {
  SimConfig c;
  c.observation = "paper";
  c.engine.torque_buildup_slow_s = 0.0;
  c.engine.torque_buildup_fast_s = 0.0;
  c.transmission.shift_model = "ideal";
  c.source_policy.gear = "fuel_optimal";
  c.source_policy.model = "true";
  c.safety.arbitration = false;
  c.reward.tracking = "linear";
  c.reward.w_accel = 4.0;
  c.reward.w_torque = 0.05;
  c.reward.w_fuel = 0.5;
  c.reward.w_gear = 0.03;
  c.reward.w_power_reserve = 0.005;
  c.reward.w_corridor = 0.0;
  c.reward.w_collision = 0.0;
  c.fleet.mass_kg.clear();
  c.fleet.rolling_resistance.clear();
  c.fleet.drag_coefficient.clear();
  c.fleet.grade_profiles.clear();
  return c;
}

void ReadSimConfig(YamlSection s, SimConfig* c) {
  s.Read("dt_s", &c->dt_s);
  s.Read("grade_profile", &c->grade_profile);
  s.Read("max_tail_s", &c->max_tail_s);
  s.Read("observation", &c->observation);

  YamlSection v = s.Section("vehicle");
  v.Read("mass_kg", &c->vehicle.mass_kg);
  v.Read("frontal_area_m2", &c->vehicle.frontal_area_m2);
  v.Read("drag_coefficient", &c->vehicle.drag_coefficient);
  v.Read("rolling_resistance", &c->vehicle.rolling_resistance);
  v.Read("wheel_radius_m", &c->vehicle.wheel_radius_m);
  v.Read("air_density_kg_m3", &c->vehicle.air_density_kg_m3);
  v.Read("gravity_mps2", &c->vehicle.gravity_mps2);
  v.Read("wheel_inertia_kg_m2", &c->vehicle.wheel_inertia_kg_m2);
  v.Read("engine_inertia_kg_m2", &c->vehicle.engine_inertia_kg_m2);
  v.Read("max_brake_torque_nm", &c->vehicle.max_brake_torque_nm);
  v.Read("max_road_speed_kmh", &c->vehicle.max_road_speed_kmh);

  YamlSection e = s.Section("engine");
  e.Read("format", &c->engine.format);
  e.Read("fuel_map", &c->engine.fuel_map);
  e.Read("full_load", &c->engine.full_load);
  e.Read("displacement_l", &c->engine.displacement_l);
  e.Read("stroke_m", &c->engine.stroke_m);
  e.Read("idle_rpm", &c->engine.idle_rpm);
  e.Read("governed_rpm", &c->engine.governed_rpm);
  e.Read("clean_region_min_torque_nm", &c->engine.clean_region_min_torque_nm);
  e.Read("fmep_c0_kpa", &c->engine.fmep_c0_kpa);
  e.Read("fmep_c1_kpa_per_mps", &c->engine.fmep_c1_kpa_per_mps);
  e.Read("fmep_c2_kpa_per_mps2", &c->engine.fmep_c2_kpa_per_mps2);
  e.Read("fuel_density_g_per_l", &c->engine.fuel_density_g_per_l);
  e.Read("torque_buildup_slow_s", &c->engine.torque_buildup_slow_s);
  e.Read("torque_buildup_fast_s", &c->engine.torque_buildup_fast_s);
  e.Read("torque_buildup_slow_rpm", &c->engine.torque_buildup_slow_rpm);
  e.Read("torque_buildup_fast_rpm", &c->engine.torque_buildup_fast_rpm);
  e.Read("vecto_grid_rpm_step", &c->engine.vecto_grid_rpm_step);
  e.Read("vecto_grid_torque_step_nm", &c->engine.vecto_grid_torque_step_nm);

  YamlSection t = s.Section("transmission");
  t.Read("gearbox", &c->transmission.gearbox);
  t.Read("final_drive_ratio", &c->transmission.final_drive_ratio);
  t.Read("driveline_efficiency", &c->transmission.driveline_efficiency);
  t.Read("shift_model", &c->transmission.shift_model);
  t.Read("traction_interruption_s", &c->transmission.traction_interruption_s);
  t.Read("min_time_between_shifts_s", &c->transmission.min_time_between_shifts_s);
  t.Read("downshift_after_upshift_s", &c->transmission.downshift_after_upshift_s);
  t.Read("upshift_after_downshift_s", &c->transmission.upshift_after_downshift_s);

  YamlSection d = s.Section("driver");
  d.Read("time_headway_s", &c->driver.time_headway_s);
  d.Read("min_gap_m", &c->driver.min_gap_m);
  d.Read("max_accel_mps2", &c->driver.max_accel_mps2);
  d.Read("comfortable_decel_mps2", &c->driver.comfortable_decel_mps2);
  d.Read("accel_exponent", &c->driver.accel_exponent);
  d.Read("accel_limit_mps2", &c->driver.accel_limit_mps2);

  YamlSection l = s.Section("lead");
  l.Read("noise_amplitude_mps", &c->lead.noise_amplitude_mps);
  l.Read("noise_window_s", &c->lead.noise_window_s);

  YamlSection p = s.Section("source_policy");
  p.Read("gear", &c->source_policy.gear);
  p.Read("model", &c->source_policy.model);
  p.Read("observer_time_constant_s", &c->source_policy.observer_time_constant_s);
  p.Read("shift_cost_g_per_s", &c->source_policy.shift_cost_g_per_s);
  p.Read("tcu_upshift_rpm_low", &c->source_policy.tcu_upshift_rpm_low);
  p.Read("tcu_upshift_rpm_high", &c->source_policy.tcu_upshift_rpm_high);
  p.Read("tcu_downshift_rpm_low", &c->source_policy.tcu_downshift_rpm_low);
  p.Read("tcu_downshift_rpm_high", &c->source_policy.tcu_downshift_rpm_high);
  p.Read("tcu_upshift_reserve", &c->source_policy.tcu_upshift_reserve);

  YamlSection sf = s.Section("safety");
  sf.Read("arbitration", &c->safety.arbitration);
  sf.Read("brake_threshold_mps2", &c->safety.brake_threshold_mps2);
  sf.Read("ttc_limit_s", &c->safety.ttc_limit_s);
  sf.Read("min_headway_s", &c->safety.min_headway_s);
  sf.Read("max_headway_s", &c->safety.max_headway_s);
  sf.Read("gap_floor_m", &c->safety.gap_floor_m);
  sf.Read("gap_cap_m", &c->safety.gap_cap_m);

  YamlSection r = s.Section("reward");
  r.Read("tracking", &c->reward.tracking);
  r.Read("accel_deadband_mps2", &c->reward.accel_deadband_mps2);
  r.Read("w_accel_outside", &c->reward.w_accel_outside);
  r.Read("w_corridor", &c->reward.w_corridor);
  r.Read("w_collision", &c->reward.w_collision);
  r.Read("w_accel", &c->reward.w_accel);
  r.Read("w_torque", &c->reward.w_torque);
  r.Read("w_fuel", &c->reward.w_fuel);
  r.Read("w_gear", &c->reward.w_gear);
  r.Read("w_power_reserve", &c->reward.w_power_reserve);
  r.Read("accel_error_max_mps2", &c->reward.accel_error_max_mps2);

  YamlSection f = s.Section("fleet");
  f.Read("mass_kg", &c->fleet.mass_kg);
  f.Read("rolling_resistance", &c->fleet.rolling_resistance);
  f.Read("drag_coefficient", &c->fleet.drag_coefficient);
  f.Read("grade_profiles", &c->fleet.grade_profiles);
}

absl::StatusOr<SimConfig> LoadSimConfig(const std::string& path) {
  ASSIGN_OR_RETURN(YamlDocument doc, YamlDocument::LoadFile(path));
  SimConfig config;
  ReadSimConfig(doc.root(), &config);
  RETURN_IF_ERROR(doc.Finish());
  absl::Status valid = config.Validate();
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", valid.message()));
  return config;
}

}  // namespace rpl::fleet_sim
