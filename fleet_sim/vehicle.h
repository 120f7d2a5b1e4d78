// Per-vehicle parameters of the longitudinal model.
#ifndef RPL_FLEET_SIM_VEHICLE_H_
#define RPL_FLEET_SIM_VEHICLE_H_

#include "fleet_sim/config.h"

namespace rpl::fleet_sim {

// The per-vehicle parameters that may vary across a fleet.
struct VehicleParams {
  double mass_kg = 0.0;
  double rolling_resistance = 0.0;
  double drag_coefficient = 0.0;
  // Derived: weight (N) and the aerodynamic factor 1/2 rho Cd A (N per (m/s)^2).
  double weight_n = 0.0;
  double aero_n_per_mps2 = 0.0;

  static VehicleParams Make(const VehicleConfig& v, double mass_kg, double rolling_resistance,
                            double drag_coefficient) {
    VehicleParams p;
    p.mass_kg = mass_kg;
    p.rolling_resistance = rolling_resistance;
    p.drag_coefficient = drag_coefficient;
    p.weight_n = mass_kg * v.gravity_mps2;
    p.aero_n_per_mps2 = 0.5 * v.air_density_kg_m3 * drag_coefficient * v.frontal_area_m2;
    return p;
  }
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_VEHICLE_H_
