// The gear oracle: an offline bound on what any gear policy can save on a known trip.
//
// With the source's ideal torque inversion the truck follows the driver's A_des exactly in
// every feasible gear, so its speed trajectory does not depend on the gears. Given that
// trajectory, dynamic programming over (step, gear) finds the gear sequence (at most one change
// per step, every gear feasible and able to deliver the torque) that burns the least fuel,
// with a cost per shift. No causal policy that keeps the trajectory can burn less: this is the
// ceiling for the gear half of a residual policy.
#ifndef RPL_FLEET_SIM_GEAR_ORACLE_H_
#define RPL_FLEET_SIM_GEAR_ORACLE_H_

#include <vector>

#include "fleet_sim/world.h"

namespace rpl::fleet_sim {

// One step of a recorded trajectory: the state before the step and the acceleration applied.
struct TrajectoryStep {
  double speed_mps = 0.0;
  double accel_mps2 = 0.0;
  double road_load_n = 0.0;
};

struct GearPlan {
  std::vector<int> gear_change;  // per step, -1, 0 or +1
  double fuel_g = 0.0;           // fuel of the plan along the trajectory
  int shifts = 0;
};

// `shift_cost_g`: grams of fuel one shift is worth (the source's q_c * dt by default).
GearPlan PlanGears(const World& w, const VehicleParams& p, int start_gear,
                   const std::vector<TrajectoryStep>& trajectory, double shift_cost_g);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_GEAR_ORACLE_H_
