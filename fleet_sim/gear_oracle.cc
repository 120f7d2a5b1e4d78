#include "fleet_sim/gear_oracle.h"

#include <limits>

#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim {

GearPlan PlanGears(const World& w, const VehicleParams& p, int start_gear,
                   const std::vector<TrajectoryStep>& trajectory, double shift_cost_g) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // A transition the drivetrain cannot serve (no feasible gear delivers the torque) stays
  // possible at a large cost, so that a plan always exists.
  constexpr double kSaturatedPenaltyG = 1e6;
  const int n = static_cast<int>(trajectory.size());
  const int ng = w.num_gears();
  const double dt = w.config().dt_s;
  std::vector<double> cost(ng + 1, kInf), next(ng + 1);
  std::vector<std::vector<signed char>> from(n, std::vector<signed char>(ng + 1, 0));
  cost[start_gear] = 0.0;
  for (int t = 0; t < n; ++t) {
    const TrajectoryStep& s = trajectory[t];
    std::fill(next.begin(), next.end(), kInf);
    for (int g0 = 1; g0 <= ng; ++g0) {
      if (cost[g0] == kInf) continue;
      for (int u = -1; u <= 1; ++u) {
        // What the transmission would do with this request.
        const int g = SaturateGear(w, g0, u, s.speed_mps);
        if (g - g0 != u) continue;
        const double torque =
            InverseDynamicsTorqueNm(w, p, g, s.speed_mps, s.accel_mps2, s.road_load_n);
        const PowertrainPoint pt = ApplyTorque(w, g, s.speed_mps, torque);
        double c = cost[g0] + pt.fuel_rate_g_per_s * dt + (u != 0 ? shift_cost_g : 0.0);
        if (torque > 0.0 && pt.wheel_torque_nm < torque * (1.0 - 1e-9)) c += kSaturatedPenaltyG;
        if (c < next[g]) {
          next[g] = c;
          from[t][g] = static_cast<signed char>(u);
        }
      }
    }
    bool any = false;
    for (int g = 1; g <= ng; ++g) any |= next[g] < kInf;
    if (!any) {
      // Every request was overridden by the transmission: follow what it forces.
      for (int g0 = 1; g0 <= ng; ++g0) {
        if (cost[g0] == kInf) continue;
        const int g = SaturateGear(w, g0, 0, s.speed_mps);
        const double c = cost[g0] + kSaturatedPenaltyG;
        if (c < next[g]) {
          next[g] = c;
          from[t][g] = static_cast<signed char>(g - g0);
        }
      }
    }
    cost.swap(next);
  }
  int best = 1;
  for (int g = 1; g <= ng; ++g) {
    if (cost[g] < cost[best]) best = g;
  }
  GearPlan plan;
  plan.gear_change.assign(n, 0);
  int g = best;
  for (int t = n - 1; t >= 0; --t) {
    const int u = from[t][g];
    plan.gear_change[t] = u;
    plan.shifts += u != 0;
    const TrajectoryStep& s = trajectory[t];
    const double torque = InverseDynamicsTorqueNm(w, p, g, s.speed_mps, s.accel_mps2, s.road_load_n);
    plan.fuel_g += ApplyTorque(w, g, s.speed_mps, torque).fuel_rate_g_per_s * dt;
    g -= u;
  }
  return plan;
}

}  // namespace rpl::fleet_sim
