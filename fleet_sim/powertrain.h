// The truck's longitudinal model, eq. (6) of the paper, and the powertrain saturation that
// turns a requested wheel torque and gear change into what is applied. Pure functions over a
// World and one vehicle's parameters; the batched Fleet and the source policy share them.
#ifndef RPL_FLEET_SIM_POWERTRAIN_H_
#define RPL_FLEET_SIM_POWERTRAIN_H_

#include <algorithm>
#include <cmath>

#include "fleet_sim/world.h"

namespace rpl::fleet_sim {

// Road load: rolling + aerodynamic + grade resistance, N (positive opposes forward motion).
inline double RoadLoadN(const VehicleParams& p, double v_mps, double sin_psi, double cos_psi) {
  return p.weight_n * (p.rolling_resistance * cos_psi + sin_psi) +
         p.aero_n_per_mps2 * v_mps * v_mps;
}

// The clutch is engaged when the wheels turn the engine at or above idle in this gear.
inline bool ClutchEngaged(const World& w, int gear, double v_mps) {
  return v_mps * w.rpm_per_mps(gear) >= w.engine().idle_rpm();
}

// M_eff of eq. (6): the mass plus wheel inertia plus, with the clutch engaged, the engine's
// inertia through the overall ratio of `gear`.
inline double EffectiveMassKg(const World& w, const VehicleParams& p, int gear, double v_mps) {
  double m = p.mass_kg + w.wheel_inertia_mass_kg();
  if (ClutchEngaged(w, gear, v_mps)) m += w.engine_inertia_mass_kg(gear);
  return m;
}

// Inverts eq. (6): the wheel torque that gives acceleration a in `gear` at speed v, N*m.
inline double InverseDynamicsTorqueNm(const World& w, const VehicleParams& p, int gear,
                                      double v_mps, double a_mps2, double road_load_n) {
  return w.config().vehicle.wheel_radius_m *
         (EffectiveMassKg(w, p, gear, v_mps) * a_mps2 + road_load_n);
}

// The applied gear for a request: the change is limited to one step; a target gear the engine
// speed limits rule out at this speed is replaced by the current gear, and a current gear that
// is itself ruled out moves one step toward a feasible one.
inline int SaturateGear(const World& w, int gear, int requested_change, double v_mps) {
  int target = std::clamp(gear + std::clamp(requested_change, -1, 1), 1, w.num_gears());
  if (w.GearFeasible(target, v_mps)) return target;
  if (w.GearFeasible(gear, v_mps)) return gear;
  double rpm = v_mps * w.rpm_per_mps(gear);
  return std::clamp(rpm > w.engine().governed_rpm() ? gear + 1 : gear - 1, 1, w.num_gears());
}

// The AMT's traction interruption and TCU timers in plant steps (all 0 with ideal shifts), and
// the rule the plant (Fleet::ShiftAllowed) and the gear oracle's plan both obey.
struct TcuTimers {
  int interruption = 0, between = 0, down_after_up = 0, up_after_down = 0;

  static TcuTimers FromConfig(const SimConfig& c) {
    TcuTimers t;
    if (c.transmission.shift_model != "amt") return t;
    auto steps = [&](double s) { return static_cast<int>(std::lround(s / c.dt_s)); };
    t.interruption = steps(c.transmission.traction_interruption_s);
    t.between = steps(c.transmission.min_time_between_shifts_s);
    t.down_after_up = steps(c.transmission.downshift_after_upshift_s);
    t.up_after_down = steps(c.transmission.upshift_after_downshift_s);
    return t;
  }
  // Whether a shift in `direction` may start `elapsed` steps after the last shift, in
  // `last_direction` (0: none), started (a shift under way is the caller's to exclude).
  bool Allows(int elapsed, int last_direction, int direction) const {
    if (elapsed < between) return false;
    if (direction < 0 && last_direction > 0 && elapsed < down_after_up) return false;
    if (direction > 0 && last_direction < 0 && elapsed < up_after_down) return false;
    return true;
  }
};

// What the powertrain does with a wheel-torque request in a gear.
struct PowertrainPoint {
  double engine_rpm = 0.0;
  double engine_torque_nm = 0.0;  // at the flywheel
  double wheel_torque_nm = 0.0;   // total applied at the wheels (engine + brakes)
  double brake_torque_nm = 0.0;   // service brakes, <= 0
  double fuel_rate_g_per_s = 0.0;
  double max_engine_torque_nm = 0.0;  // full load at engine_rpm
  bool engaged = false;
};

// Saturates `request_nm` (at the wheels): positive torque up to the full-load curve; negative
// torque first to engine braking down to the motoring torque (clutch engaged), the rest to the
// service brakes up to their limit. Below idle in first gear the clutch slips: the engine
// runs at idle and drives, but cannot brake.
// `engine_torque_cap_nm` is a further limit on the engine's positive torque (the torque
// build-up lag); max_engine_torque_nm stays the static full load.
inline PowertrainPoint ApplyTorque(const World& w, int gear, double v_mps, double request_nm,
                                   double engine_torque_cap_nm = 1e300) {
  const EngineModel& e = w.engine();
  PowertrainPoint pt;
  const double rpm = v_mps * w.rpm_per_mps(gear);
  pt.engaged = rpm >= e.idle_rpm();
  pt.engine_rpm = std::min(std::max(rpm, e.idle_rpm()), e.governed_rpm());
  const EngineModel::SpeedIndex s = e.Index(pt.engine_rpm);
  pt.max_engine_torque_nm = e.MaxTorqueAt(s);
  if (request_nm >= 0.0) {
    pt.engine_torque_nm = std::min(request_nm * w.inv_drive_factor(gear),
                                   std::min(pt.max_engine_torque_nm, engine_torque_cap_nm));
    pt.wheel_torque_nm = pt.engine_torque_nm * w.drive_factor(gear);
  } else {
    double engine_wheel = 0.0;
    if (pt.engaged) {
      pt.engine_torque_nm = std::max(request_nm * w.inv_brake_factor(gear), e.MotoringTorqueAt(s));
      engine_wheel = pt.engine_torque_nm * w.brake_factor(gear);
    }
    pt.brake_torque_nm =
        std::max(request_nm - engine_wheel, -w.config().vehicle.max_brake_torque_nm);
    pt.wheel_torque_nm = engine_wheel + pt.brake_torque_nm;
  }
  pt.fuel_rate_g_per_s = e.FuelRateAt(s, pt.engine_torque_nm);
  return pt;
}

// The powertrain during an AMT shift: the clutch is open, so the engine gives no torque at the
// wheels and the service brakes take any negative request (up to their limit). The engine
// moves from `from_rpm` to the new gear's speed over the interruption (`progress` of it done
// at the end of this step, in (0, 1]); on a downshift it is revved up to match (the torque
// that accelerates its inertia over the interruption, fuelled from the map), otherwise it
// runs at its zero-torque point.
inline PowertrainPoint InterruptedPowertrain(const World& w, int new_gear, double v_mps,
                                             double request_nm, double from_rpm, double progress) {
  const EngineModel& e = w.engine();
  PowertrainPoint pt;
  const double to_rpm = std::clamp(v_mps * w.rpm_per_mps(new_gear), e.idle_rpm(), e.governed_rpm());
  pt.engine_rpm = from_rpm + progress * (to_rpm - from_rpm);
  const EngineModel::SpeedIndex s = e.Index(pt.engine_rpm);
  pt.max_engine_torque_nm = e.MaxTorqueAt(s);
  const double interruption_s = w.config().transmission.traction_interruption_s;
  if (to_rpm > from_rpm && interruption_s > 0.0) {
    pt.engine_torque_nm = std::min(w.config().vehicle.engine_inertia_kg_m2 * (to_rpm - from_rpm) *
                                       (M_PI / 30.0) / interruption_s,
                                   pt.max_engine_torque_nm);
  }
  pt.brake_torque_nm = std::max(std::min(request_nm, 0.0), -w.config().vehicle.max_brake_torque_nm);
  pt.wheel_torque_nm = pt.brake_torque_nm;
  pt.fuel_rate_g_per_s = e.FuelRateAt(s, pt.engine_torque_nm);
  return pt;
}

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_POWERTRAIN_H_
