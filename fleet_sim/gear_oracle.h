// The gear oracle: an offline plan of what a gear policy can save on a known trip.
//
// With the source's ideal torque inversion and instantaneous shifts the truck follows the
// driver's A_des exactly in every feasible gear, so its speed trajectory does not depend on
// the gears. Given that trajectory, dynamic programming over (step, gear) finds the gear
// sequence (at most one change per step, every gear feasible and able to deliver the torque)
// that burns the least fuel, with a cost per shift. No causal policy that keeps the trajectory
// can burn less: this is the ceiling for the gear half of a residual policy.
//
// With the AMT the DP state also holds the TCU's timers (steps since the last shift started,
// its direction), so that the plan obeys them as the plant does, and a shift is priced at the
// traction its interruption withholds, made up later at 40 % engine efficiency. The trajectory
// is still the source's recorded one: the approximation is that the planned shifts do not
// change it (they do, by their interruptions), so on the AMT plant the oracle is a strong gear
// rule, not a bound (fleet_sim/README.md, "Headroom probes").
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
  std::vector<int> gear;         // per step, the gear engaged by it
  double fuel_g = 0.0;           // fuel of the plan along the trajectory
  int shifts = 0;
};

// `shift_cost_g`: grams of fuel one shift is worth (the source's q_c * dt by default).
GearPlan PlanGears(const World& w, const VehicleParams& p, int start_gear,
                   const std::vector<TrajectoryStep>& trajectory, double shift_cost_g);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_GEAR_ORACLE_H_
