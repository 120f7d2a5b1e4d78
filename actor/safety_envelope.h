// The vehicle's safety envelope: the last step between any policy and the truck. Whatever the
// weights (or a policy's controller scales) say, the command handed to the simulator keeps
//   - the residual |torque - source torque| <= max_residual_torque_nm (RPL; the RL agent has no
//     source to be a residual of),
//   - the applied wheel torque in [min_torque_nm, max_torque_nm] (a non-finite torque becomes
//     the source torque, or 0 for RL, and counts as a torque clamp),
//   - the gear change in {-1, 0, +1} and the resulting gear in 1..num_gears (else no change),
//   - the driver's braking: while the driver asks for more than driver_brake_threshold_mps2 of
//     deceleration, or the time to collision is under driver_ttc_limit_s, the source's torque
//     caps the command (a policy may add braking, never remove it; the simulator's own
//     arbitration, fleet_sim's safety section, applies the same rule inside the plant).
// RunActor applies it to every vehicle's command every step, the source-only steps included,
// right before fleet_sim::Fleet::Step, so no path of the actor bypasses it. `rpl train` does
// not use it (its results stay as they were).
#ifndef RPL_ACTOR_SAFETY_ENVELOPE_H_
#define RPL_ACTOR_SAFETY_ENVELOPE_H_

#include "absl/status/status.h"
#include "policy/controller.h"

namespace rpl::actor {

struct SafetyConfig {
  // Largest residual torque at the wheels, N*m, > 0. Default 5000 (the default
  // controller.rpl_torque_scale_nm: a default policy is never clamped).
  double max_residual_torque_nm = 5000.0;
  // Bounds of the applied (mixed) wheel torque, N*m, min < max. Default -60000 .. 60000.
  double min_torque_nm = -60000.0;
  double max_torque_nm = 60000.0;
  // A policy whose creation time is older than this many seconds is not applied (reason
  // "expired"), and the vehicles drop the one acting for the source policy alone once it gets
  // that old. >= 0; 0 (the default): no limit.
  double max_policy_age_s = 0.0;
  // The driver's braking floor (below 0; default -1.0 m/s^2) and the time-to-collision under
  // which it applies too (>= 0; default 4 s; 0: never by TTC).
  double driver_brake_threshold_mps2 = -1.0;
  double driver_ttc_limit_s = 4.0;

  // InvalidArgument naming the field ("safety.max_torque_nm (...) ...").
  absl::Status Validate() const;
};

// Which bounds one command hit.
struct EnvelopeClamps {
  bool residual = false;
  bool torque = false;
  bool gear = false;
  bool driver = false;  // the driver's braking capped the command
  // The policy's residual after its bound (RPL; 0 for RL): what the policy adds to the source.
  // The torque bounds may move the command further from the source; that is the envelope's
  // doing and not counted here.
  double residual_nm = 0.0;
};

// What the vehicle knows of its driver and the road ahead this step.
struct DriverContext {
  double desired_accel_mps2 = 0.0;  // the driver's A_des
  double gap_m = 1e9;               // radar: gap to the lead
  double closing_speed_mps = 0.0;   // radar: ego minus lead speed, > 0 when closing
};

// The command inside the envelope. `source_torque_nm` is the source policy's torque this step,
// `gear` the gear engaged now (1..num_gears); without `driver` there is no braking floor.
policy::TruckCommand ApplySafetyEnvelope(const SafetyConfig& safety, policy::AgentKind kind,
                                         double source_torque_nm, int gear, int num_gears,
                                         policy::TruckCommand cmd, EnvelopeClamps* clamps,
                                         const DriverContext* driver = nullptr);

}  // namespace rpl::actor

#endif  // RPL_ACTOR_SAFETY_ENVELOPE_H_
