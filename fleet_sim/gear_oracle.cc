#include "fleet_sim/gear_oracle.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim {

namespace {

// Diesel's lower heating value (ADVISOR's, as engine.cc) and the engine efficiency at which
// traction lost to an AMT shift is made up afterwards (near the map's best, 0.40).
constexpr double kLowerHeatingValueJPerG = 42780.0;
constexpr double kMakeUpEfficiency = 0.40;

}  // namespace

GearPlan PlanGears(const World& w, const VehicleParams& p, int start_gear,
                   const std::vector<TrajectoryStep>& trajectory, double shift_cost_g) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // A transition the drivetrain cannot serve (no feasible gear delivers the torque) stays
  // possible at a large cost, so that a plan always exists.
  constexpr double kSaturatedPenaltyG = 1e6;
  const SimConfig& cfg = w.config();
  const int n = static_cast<int>(trajectory.size());
  const int ng = w.num_gears();
  const double dt = cfg.dt_s;
  // The TCU's timers as the plant applies them (Fleet::ShiftAllowed), in steps: the DP state is
  // (gear, steps since the last shift started capped at `cap`, that shift's direction).
  const bool amt = cfg.transmission.shift_model == "amt";
  const TcuTimers tcu = TcuTimers::FromConfig(cfg);
  const int interruption = tcu.interruption;
  const int cap = std::max({tcu.between, tcu.down_after_up, tcu.up_after_down, interruption, 1});
  const double interruption_s = amt ? cfg.transmission.traction_interruption_s : 0.0;
  // State index: (gear, since, dir) with dir 0 = down, 1 = up.
  const int per_gear = (cap + 1) * 2;
  const int states = (ng + 1) * per_gear;
  auto index = [&](int g, int since, int dir) { return g * per_gear + since * 2 + dir; };
  std::vector<double> cost(states, kInf), next(states);
  std::vector<std::vector<int>> from(n, std::vector<int>(states, -1));
  cost[index(start_gear, cap, 1)] = 0.0;
  for (int t = 0; t < n; ++t) {
    const TrajectoryStep& s = trajectory[t];
    std::fill(next.begin(), next.end(), kInf);
    for (int g0 = 1; g0 <= ng; ++g0) {
      for (int since = 0; since <= cap; ++since) {
        for (int dir = 0; dir < 2; ++dir) {
          const int k0 = index(g0, since, dir);
          if (cost[k0] == kInf) continue;
          // A shift under way (the clutch open) finishes before another may start.
          const bool shifting = since + 1 <= interruption && since < cap;
          for (int u = -1; u <= 1; ++u) {
            if (u != 0 && shifting) continue;
            if (u != 0 && !tcu.Allows(since + 1, dir == 1 ? 1 : -1, u)) continue;
            // What the transmission would do with this request.
            const int g = SaturateGear(w, g0, u, s.speed_mps);
            if (g - g0 != u) continue;
            const double torque =
                InverseDynamicsTorqueNm(w, p, g, s.speed_mps, s.accel_mps2, s.road_load_n);
            const PowertrainPoint pt = ApplyTorque(w, g, s.speed_mps, torque);
            double c = cost[k0] + pt.fuel_rate_g_per_s * dt;
            if (u != 0) {
              // The shift's price: q_c*dt, and with the AMT the traction the interruption
              // withholds, made up later at the engine's good efficiency.
              const double traction_w =
                  std::max(0.0, torque / cfg.vehicle.wheel_radius_m) * s.speed_mps;
              c += shift_cost_g +
                   traction_w * interruption_s / (kMakeUpEfficiency * kLowerHeatingValueJPerG);
            }
            if (torque > 0.0 && pt.wheel_torque_nm < torque * (1.0 - 1e-9)) c += kSaturatedPenaltyG;
            const int k =
                u != 0 ? index(g, 0, u > 0 ? 1 : 0) : index(g, std::min(since + 1, cap), dir);
            if (c < next[k]) {
              next[k] = c;
              from[t][k] = k0;
            }
          }
        }
      }
    }
    bool any = false;
    for (double c : next) any |= c < kInf;
    if (!any) {
      // Every request was overridden by the transmission: follow what it forces.
      for (int k0 = 0; k0 < states; ++k0) {
        if (cost[k0] == kInf) continue;
        const int g0 = k0 / per_gear, since = (k0 % per_gear) / 2, dir = k0 % 2;
        const int g = SaturateGear(w, g0, 0, s.speed_mps);
        const int k =
            g != g0 ? index(g, 0, g > g0 ? 1 : 0) : index(g, std::min(since + 1, cap), dir);
        const double c = cost[k0] + kSaturatedPenaltyG;
        if (c < next[k]) {
          next[k] = c;
          from[t][k] = k0;
        }
      }
    }
    cost.swap(next);
  }
  int best = 0;
  for (int k = 0; k < states; ++k) {
    if (cost[k] < cost[best]) best = k;
  }
  GearPlan plan;
  plan.gear_change.assign(n, 0);
  plan.gear.assign(n, start_gear);
  int k = best;
  for (int t = n - 1; t >= 0; --t) {
    const int k0 = from[t][k];
    const int g = k / per_gear, g0 = k0 / per_gear;
    const int u = g - g0;
    plan.gear_change[t] = u;
    plan.gear[t] = g;
    plan.shifts += u != 0;
    const TrajectoryStep& s = trajectory[t];
    const double torque = InverseDynamicsTorqueNm(w, p, g, s.speed_mps, s.accel_mps2, s.road_load_n);
    plan.fuel_g += ApplyTorque(w, g, s.speed_mps, torque).fuel_rate_g_per_s * dt;
    k = k0;
  }
  return plan;
}

}  // namespace rpl::fleet_sim
