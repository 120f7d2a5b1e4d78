// The source policy the truck shipped with (Section 4.1 of the paper): traction torque from
// inverting eq. (6) for the driver's A_des, and the instantaneous fuel-optimal gear over the
// feasible {-1, 0, +1}, minimising J = fuel rate + q_c*|u_g|; or an OEM-style TCU schedule.
// Which model the inversion uses (the truck's own or the nominal one with feedback) is the
// Fleet's business: these functions take the parameters and the road load to invert with. A
// fixed engine-speed shift schedule is kept beside them as the comparison a conventional
// controller would use.
#ifndef RPL_FLEET_SIM_SOURCE_POLICY_H_
#define RPL_FLEET_SIM_SOURCE_POLICY_H_

#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim {

struct SourceAction {
  double torque_nm = 0.0;  // wheel-torque request
  int gear_change = 0;     // -1, 0, +1
};

// Below this speed the truck is at rest.
inline constexpr double kStoppedMps = 0.01;

// The driver's demand below which a stopped truck stays held (a stop-and-go controller's
// standstill hold: the IDM creeps toward a stopped lead with demands of a few mm/s^2).
inline constexpr double kLaunchAccelMps2 = 0.05;

// The source's torque for A_des in `gear`. At rest with the driver not asking to move off,
// the truck is held (no traction torque: the engine idles) instead of being asked for the
// rolling-resistance torque, which a real controller does not request at a standstill.
inline double SourceTorqueNm(const World& w, const VehicleParams& p, int gear, double v_mps,
                             double a_des_mps2, double road_load_n) {
  double t = InverseDynamicsTorqueNm(w, p, gear, v_mps, a_des_mps2, road_load_n);
  if (v_mps < kStoppedMps && a_des_mps2 < kLaunchAccelMps2) t = std::min(t, 0.0);
  return t;
}

// Fuel-optimal source action. A candidate gear that cannot deliver the inverted torque is
// skipped; when none can, the candidate with the most wheel torque is chosen. Ties keep the
// current gear. `road_load_n` is the road load the source assumes at the current state;
// `up_ok` / `down_ok` say whether the TCU would start that shift now.
inline SourceAction FuelOptimalSourceAction(const World& w, const VehicleParams& p, int gear,
                                            double v_mps, double a_des_mps2, double road_load_n,
                                            bool up_ok = true, bool down_ok = true) {
  const double q_c = w.config().source_policy.shift_cost_g_per_s;
  SourceAction best;
  double best_cost = 1e300;
  double strongest_nm = -1e300;
  SourceAction strongest;
  bool any_feasible = false;
  for (int u : {0, -1, 1}) {
    if ((u > 0 && !up_ok) || (u < 0 && !down_ok)) continue;
    int g = gear + u;
    if (!w.GearFeasible(g, v_mps)) continue;
    any_feasible = true;
    double torque = SourceTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n);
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
  return {SourceTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n), g - gear};
}

// An OEM-style TCU shift schedule: the upshift and downshift engine speeds rise linearly with
// the pedal (the demanded share of full-load torque) between their zero- and full-pedal
// values; an upshift needs the new gear to deliver the demand with `tcu_upshift_reserve` of
// full load to spare and to stay above the downshift speed; a demand the gear cannot deliver
// (kick-down) or an engine speed below the downshift line shifts down. One step at a time.
inline SourceAction TcuSourceAction(const World& w, const VehicleParams& p, int gear, double v_mps,
                                    double a_des_mps2, double road_load_n, bool up_ok = true,
                                    bool down_ok = true) {
  const SourcePolicyConfig& c = w.config().source_policy;
  const EngineModel& e = w.engine();
  const double torque = SourceTorqueNm(w, p, gear, v_mps, a_des_mps2, road_load_n);
  const double rpm = v_mps * w.rpm_per_mps(gear);
  const double engine_rpm = std::clamp(rpm, e.idle_rpm(), e.governed_rpm());
  const double demand_nm = std::max(0.0, torque) * w.inv_drive_factor(gear);
  const double pedal = std::min(1.0, demand_nm / e.MaxTorqueNm(engine_rpm));
  const double up_rpm =
      c.tcu_upshift_rpm_low + pedal * (c.tcu_upshift_rpm_high - c.tcu_upshift_rpm_low);
  const double down_rpm =
      c.tcu_downshift_rpm_low + pedal * (c.tcu_downshift_rpm_high - c.tcu_downshift_rpm_low);
  int u = 0;
  if (!w.GearFeasible(gear, v_mps)) {
    u = SaturateGear(w, gear, 0, v_mps) - gear;
  } else if (up_ok && rpm > up_rpm && w.GearFeasible(gear + 1, v_mps)) {
    const double up_engine_rpm = v_mps * w.rpm_per_mps(gear + 1);
    const double up_torque = SourceTorqueNm(w, p, gear + 1, v_mps, a_des_mps2, road_load_n);
    const double up_demand = std::max(0.0, up_torque) * w.inv_drive_factor(gear + 1);
    if (up_engine_rpm > down_rpm &&
        up_demand <= (1.0 - c.tcu_upshift_reserve) * e.MaxTorqueNm(up_engine_rpm)) {
      u = 1;
    }
  }
  if (u == 0 && down_ok && gear > 1 && w.GearFeasible(gear - 1, v_mps) && v_mps >= kStoppedMps &&
      (rpm < down_rpm || demand_nm > e.MaxTorqueNm(engine_rpm))) {
    u = -1;
  }
  const int g = gear + u;
  return {SourceTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n), u};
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
  return {SourceTorqueNm(w, p, g, v_mps, a_des_mps2, road_load_n), g - gear};
}

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_SOURCE_POLICY_H_
