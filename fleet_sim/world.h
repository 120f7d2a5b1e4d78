// What every simulated truck of a fleet shares: the engine, the gearbox, the road, the drive
// cycles, and the constants derived from them. Immutable after Create(); safe to share
// between threads.
#ifndef RPL_FLEET_SIM_WORLD_H_
#define RPL_FLEET_SIM_WORLD_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/engine.h"
#include "fleet_sim/gearbox.h"
#include "fleet_sim/road.h"
#include "fleet_sim/vehicle.h"

namespace rpl::fleet_sim {

class World {
 public:
  // Validates `config`, loads the engine, gearbox and grade profile it names. `cycles` must
  // not be empty.
  static absl::StatusOr<std::shared_ptr<const World>> Create(const SimConfig& config,
                                                             std::vector<DriveCycle> cycles);

  const SimConfig& config() const { return config_; }
  const EngineModel& engine() const { return engine_; }
  const Gearbox& gearbox() const { return gearbox_; }
  // The route grade profiles: fleet.grade_profiles in order, or the one grade_profile (flat
  // when empty). Vehicle specs name one by index.
  const RoadGrade& road(int k = 0) const { return roads_[k]; }
  int num_roads() const { return static_cast<int>(roads_.size()); }
  const std::string& road_name(int k) const { return road_names_[k]; }
  const std::vector<DriveCycle>& cycles() const { return cycles_; }
  int num_gears() const { return gearbox_.num_gears(); }

  // Engine rpm per m/s of vehicle speed in gear g (1-based), clutch engaged.
  double rpm_per_mps(int gear) const { return rpm_per_mps_[gear]; }
  // Engine (and gearbox input) inertia reflected to the vehicle in gear g, kg.
  double engine_inertia_mass_kg(int gear) const { return engine_mass_[gear]; }
  // Engine torque -> wheel torque when the engine drives (ratio * efficiency) and when it
  // brakes (ratio / efficiency), and their inverses.
  double drive_factor(int gear) const { return drive_factor_[gear]; }
  double inv_drive_factor(int gear) const { return inv_drive_factor_[gear]; }
  double brake_factor(int gear) const { return brake_factor_[gear]; }
  double inv_brake_factor(int gear) const { return inv_brake_factor_[gear]; }
  // The configured vehicle (Table 1 by default), before any per-vehicle variation.
  const VehicleParams& nominal_params() const { return nominal_; }
  // Wheel and axle inertia as an equivalent mass, kg.
  double wheel_inertia_mass_kg() const { return wheel_mass_kg_; }
  // T_max of eq. (2): full-load torque through first gear, at the wheels, N*m.
  double max_wheel_torque_nm() const { return max_wheel_torque_nm_; }
  // v0 of the driver model and the truck's governed road speed, m/s.
  double max_road_speed_mps() const { return config_.vehicle.max_road_speed_kmh / 3.6; }
  // Whether the engine has a torque build-up lag at all (EngineConfig's time constants).
  bool torque_buildup() const {
    return config_.engine.torque_buildup_slow_s > 0.0 || config_.engine.torque_buildup_fast_s > 0.0;
  }
  // 1 - exp(-dt/tau(rpm)) of the torque build-up lag (EngineConfig), 1 without a lag.
  double TorqueBuildupGain(double rpm) const {
    double x = (rpm - buildup_rpm0_) * buildup_inv_step_;
    if (x <= 0.0) return buildup_gain_.front();
    size_t i = static_cast<size_t>(x);
    if (i + 1 >= buildup_gain_.size()) return buildup_gain_.back();
    double f = x - i;
    return buildup_gain_[i] + f * (buildup_gain_[i + 1] - buildup_gain_[i]);
  }

  // Gear g can run at speed v: engine speed at or below the governed speed and at or above
  // idle, except in first gear, where the clutch slips below idle.
  bool GearFeasible(int gear, double v_mps) const {
    if (gear < 1 || gear > num_gears()) return false;
    double rpm = v_mps * rpm_per_mps_[gear];
    return rpm <= engine_.governed_rpm() && (rpm >= engine_.idle_rpm() || gear == 1);
  }

  // P_r,max of eq. (2): the largest engine power any feasible gear offers at speed v, W.
  double MaxPowerReserveW(double v_mps) const {
    double x = std::max(0.0, v_mps) * kPowerTableInvStep;
    size_t i = static_cast<size_t>(x);
    if (i + 1 >= max_power_.size()) return max_power_.back();
    double f = x - i;
    return max_power_[i] + f * (max_power_[i + 1] - max_power_[i]);
  }

 private:
  World() = default;
  static constexpr double kPowerTableInvStep = 10.0;  // 0.1 m/s steps

  SimConfig config_;
  EngineModel engine_;
  Gearbox gearbox_;
  std::vector<RoadGrade> roads_;
  std::vector<std::string> road_names_;
  std::vector<DriveCycle> cycles_;
  std::vector<double> rpm_per_mps_;  // index 1..N (0 unused)
  std::vector<double> engine_mass_;  // index 1..N
  std::vector<double> drive_factor_, brake_factor_, inv_drive_factor_, inv_brake_factor_;
  VehicleParams nominal_;
  double wheel_mass_kg_ = 0.0;
  double max_wheel_torque_nm_ = 0.0;
  std::vector<double> max_power_;
  std::vector<double> buildup_gain_;
  double buildup_rpm0_ = 0.0, buildup_inv_step_ = 1.0;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_WORLD_H_
