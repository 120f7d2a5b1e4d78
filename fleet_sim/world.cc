#include "fleet_sim/world.h"

#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "common/data_dir.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {

absl::StatusOr<std::shared_ptr<const World>> World::Create(const SimConfig& config,
                                                           std::vector<DriveCycle> cycles) {
  RETURN_IF_ERROR(config.Validate());
  if (cycles.empty()) return absl::InvalidArgumentError("a world needs at least one cycle");
  std::shared_ptr<World> w(new World());
  w->config_ = config;
  ASSIGN_OR_RETURN(w->engine_, EngineModel::Load(config.engine));
  ASSIGN_OR_RETURN(w->gearbox_, LoadGearbox(config.transmission));
  // One grade_profile, when set, is every vehicle's road; otherwise the fleet's profiles.
  std::vector<std::string> roads = config.fleet.grade_profiles;
  if (!config.grade_profile.empty()) roads = {config.grade_profile};
  if (roads.empty()) roads = {"flat"};
  for (const std::string& name : roads) {
    w->road_names_.push_back(name);
    if (name == "flat") {
      w->roads_.emplace_back();
      continue;
    }
    // A bare name is a profile in data/road/; anything else a path (or data-relative path).
    const bool bare = name.find('/') == std::string::npos && name.find('.') == std::string::npos;
    ASSIGN_OR_RETURN(RoadGrade road,
                     RoadGrade::Load(ResolveDataPath(bare ? "road/" + name + ".csv" : name)));
    w->roads_.push_back(std::move(road));
  }
  w->cycles_ = std::move(cycles);

  const double r = config.vehicle.wheel_radius_m;
  const int n = w->gearbox_.num_gears();
  w->rpm_per_mps_.assign(n + 1, 0.0);
  w->engine_mass_.assign(n + 1, 0.0);
  w->drive_factor_.assign(n + 1, 1.0);
  w->brake_factor_.assign(n + 1, 1.0);
  w->nominal_ =
      VehicleParams::Make(config.vehicle, config.vehicle.mass_kg, config.vehicle.rolling_resistance,
                          config.vehicle.drag_coefficient);
  for (int g = 1; g <= n; ++g) {
    double i = w->gearbox_.OverallRatio(g);
    w->rpm_per_mps_[g] = i / r * 30.0 / std::numbers::pi;
    w->engine_mass_[g] = config.vehicle.engine_inertia_kg_m2 * i * i / (r * r);
    w->drive_factor_[g] = i * w->gearbox_.efficiency;
    w->brake_factor_[g] = i / w->gearbox_.efficiency;
  }
  w->inv_drive_factor_.assign(n + 1, 1.0);
  w->inv_brake_factor_.assign(n + 1, 1.0);
  for (int g = 1; g <= n; ++g) {
    w->inv_drive_factor_[g] = 1.0 / w->drive_factor_[g];
    w->inv_brake_factor_[g] = 1.0 / w->brake_factor_[g];
  }
  w->wheel_mass_kg_ = config.vehicle.wheel_inertia_kg_m2 / (r * r);
  w->max_wheel_torque_nm_ =
      w->engine_.PeakTorqueNm() * w->gearbox_.OverallRatio(1) * w->gearbox_.efficiency;

  // The torque build-up gain over engine speed: tau falls linearly between the two speeds.
  {
    const EngineConfig& ec = config.engine;
    constexpr int kPoints = 33;
    w->buildup_rpm0_ = ec.torque_buildup_slow_rpm;
    const double step = (ec.torque_buildup_fast_rpm - ec.torque_buildup_slow_rpm) / (kPoints - 1);
    w->buildup_inv_step_ = 1.0 / step;
    for (int k = 0; k < kPoints; ++k) {
      double f = static_cast<double>(k) / (kPoints - 1);
      double tau =
          ec.torque_buildup_slow_s + f * (ec.torque_buildup_fast_s - ec.torque_buildup_slow_s);
      w->buildup_gain_.push_back(tau > 0.0 ? 1.0 - std::exp(-config.dt_s / tau) : 1.0);
    }
  }

  // P_r,max over speed, up to the speed where the top gear reaches the governed speed.
  const EngineModel& e = w->engine_;
  double v_top = e.governed_rpm() / w->rpm_per_mps_[n];
  size_t points = static_cast<size_t>(v_top * kPowerTableInvStep) + 2;
  for (size_t k = 0; k < points; ++k) {
    double v = k / kPowerTableInvStep;
    double best = 0.0;
    for (int g = 1; g <= n; ++g) {
      if (!w->GearFeasible(g, v)) continue;
      double rpm = std::max(v * w->rpm_per_mps_[g], e.idle_rpm());
      best = std::max(best, e.MaxTorqueNm(rpm) * rpm * std::numbers::pi / 30.0);
    }
    w->max_power_.push_back(best);
  }
  return std::shared_ptr<const World>(std::move(w));
}

}  // namespace rpl::fleet_sim
