// What a truck of the batched simulator reports to its agent each step: the VehicleObservation
// of fleet_sim::Fleet truck i, with the radar's gap, closing speed and time headway. Shared by
// the vehicle actor, rpl train and rpl eval, so that all three see the same state.
#ifndef RPL_POLICY_FLEET_OBSERVATION_H_
#define RPL_POLICY_FLEET_OBSERVATION_H_

#include "fleet_sim/fleet.h"
#include "policy/controller.h"

namespace rpl::policy {

// Truck i's state now, with the source's action for it (Fleet::SourceActions).
VehicleObservation ObserveVehicle(const fleet_sim::Fleet& fleet, int i, double source_torque_nm,
                                  int source_gear_change);

}  // namespace rpl::policy

#endif  // RPL_POLICY_FLEET_OBSERVATION_H_
