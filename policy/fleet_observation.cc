#include "policy/fleet_observation.h"

namespace rpl::policy {

VehicleObservation ObserveVehicle(const fleet_sim::Fleet& fleet, int i, double source_torque_nm,
                                  int source_gear_change) {
  VehicleObservation v;
  v.speed_mps = fleet.speed_mps(i);
  v.accel_mps2 = fleet.accel_mps2(i);
  v.desired_accel_mps2 = fleet.desired_accel_mps2(i);
  v.gear = fleet.gear(i);
  v.source_torque_nm = source_torque_nm;
  v.source_gear_change = source_gear_change;
  v.gap_m = fleet.gap_m(i);
  v.closing_speed_mps = fleet.closing_speed_mps(i);
  v.time_headway_s = fleet.time_headway_s(i);
  for (int u = -1; u <= 1; ++u) {
    v.source_torque_for_change_nm[u + 1] =
        u == source_gear_change ? source_torque_nm : fleet.SourceTorque(i, fleet.EngagedGear(i, u));
  }
  return v;
}

}  // namespace rpl::policy
