#include "fleet_sim/world.h"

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
  if (!config.grade_profile.empty()) {
    ASSIGN_OR_RETURN(w->road_, RoadGrade::Load(ResolveDataPath(config.grade_profile)));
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
