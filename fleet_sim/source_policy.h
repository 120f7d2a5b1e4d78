// The source policy the truck shipped with (Section 4.1 of the paper): traction torque from
// inverting eq. (6) for the driver's A_des, and the instantaneous fuel-optimal gear over the
// feasible {-1, 0, +1}, minimising J = fuel rate + q_c*|u_g|. A fixed engine-speed shift
// schedule is kept beside it as the comparison a conventional controller would use.
#ifndef RPL_FLEET_SIM_SOURCE_POLICY_H_
#define RPL_FLEET_SIM_SOURCE_POLICY_H_

#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim {

struct SourceAction {
  double torque_nm = 0.0;  // wheel-torque request
  int gear_change = 0;     // -1, 0, +1
};

// Fuel-optimal source action. A candidate gear that cannot deliver the inverted torque is
// skipped; when none can, the candidate with the most wheel torque is chosen. Ties keep the
// current gear. `road_load_n` is RoadLoadN at the current state.
inline SourceAction FuelOptimalSourceAction(const World& w, const VehicleParams& p, int gear,
                                            double v_mps, double a_des_mps2, double road_load_n) {
  const double q_c = w.config().source_policy.shift_cost_g_per_s;
  SourceAction best;
  double best_cost = 1e300;
  double strongest_nm = -1e300;
  SourceAction strongest;
  bool any_feasible = false;
  for (int u : {0, -1, 1}) {
    int g = gear + u;
    if (!w.GearFeasible(g, v_mps)) continue;
    any_feasible = true;
    double torque = InverseDynamicsTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n);
    PowertrainPoint pt = ApplyTorque(w, g, v_mps, torque);
    if (pt.wheel_torque_nm > strongest_nm) {
      strongest_nm = pt.wheel_torque_nm;
      strongest = {torque, u};
    }
    if (torque > 0.0 && pt.wheel_torque_nm < torque * (1.0 - 1e-9)) continue;  // saturated
    double cost = pt.fuel_rate_g_per_s + q_c * (u != 0);
    if (cost < best_cost) {
      best_cost = cost;
      best = {torque, u};
    }
  }
  if (best_cost < 1e300) return best;
  if (any_feasible) return strongest;
  // No candidate is feasible: the transmission will force a step; invert for that gear.
  int g = SaturateGear(w, gear, 0, v_mps);
  return {InverseDynamicsTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n), g - gear};
}

// A conventional engine-speed shift schedule: up one gear above `upshift_rpm`, down one below
// `downshift_rpm` (when the new gear is feasible); torque from the same inversion.
inline SourceAction ShiftScheduleAction(const World& w, const VehicleParams& p, int gear,
                                        double v_mps, double a_des_mps2, double road_load_n,
                                        double upshift_rpm, double downshift_rpm) {
  double rpm = v_mps * w.rpm_per_mps(gear);
  int u = 0;
  if (rpm > upshift_rpm && w.GearFeasible(gear + 1, v_mps)) {
    u = 1;
  } else if (rpm < downshift_rpm && gear > 1 && w.GearFeasible(gear - 1, v_mps)) {
    u = -1;
  }
  int g = SaturateGear(w, gear, u, v_mps);
  return {InverseDynamicsTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n), g - gear};
}

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_SOURCE_POLICY_H_
