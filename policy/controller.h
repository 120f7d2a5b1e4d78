// How an agent sees the truck and how its action reaches the truck. Shared by the vehicle
// actor and the learner's training loop, so that both build exactly the same observations.
//
// RL agent (from scratch):  s = [V_e, A_e, A_des, n_g]; the action is applied as it is.
// RPL agent (residual):     s = [V_e, A_e, A_des, n_g, T_s, u_g,s]; the applied action is the
//                           source action plus the residual, eq. (1), the gear change limited to
//                           one step (the paper's summed residual; the bias-free head gives
//                           the applied change itself, see MixAction). Until the residual is
//                           switched on (the gate) the source action is applied alone.
//
// Two observation modes (SimConfig::observation): "paper" is the state above (4 / 6 inputs);
// "eco_assist" appends what the truck's ACC/AEB radar measures (7 / 9 inputs):
//   gap to the lead          d / 100 m, clipped to [0, 3]
//   closing speed            (V_e - V_lead) / 10 m/s, clipped to [-3, 3] (> 0: closing)
//   time headway             t_h / 10 s, t_h capped at 10 s (Fleet::kMaxHeadwayS): [0, 1]
// The scales are fixed (kGapScaleM, ...), not ControllerConfig fields, so that a policy file's
// input size alone says which state it reads (PolicyFromWeights infers the mode from it).
// The mode is its own argument of ObservationSize and BuildObservation; the paper's inputs
// are the same values in both modes.
#ifndef RPL_POLICY_CONTROLLER_H_
#define RPL_POLICY_CONTROLLER_H_

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "policy/hybrid_policy.h"

namespace rpl::policy {

enum class AgentKind { kRl, kRpl };
const char* AgentKindName(AgentKind kind);  // "rl", "rpl"
absl::StatusOr<AgentKind> ParseAgentKind(const std::string& name);

struct ControllerConfig {
  // N*m at the wheels per unit of normalised torque action: the whole request for the RL
  // agent, the residual for the RPL agent. Actions are clipped to [-1, 1] before scaling.
  double rl_torque_scale_nm = 25000.0;
  double rpl_torque_scale_nm = 5000.0;
  // Observation scaling: speed / speed_scale, accelerations / accel_scale, torque / torque.
  double speed_scale_mps = 30.0;
  double accel_scale_mps2 = 2.0;
  double source_torque_scale_nm = 20000.0;
  int num_gears = 10;
  // The decision interval in plant steps: the agent decides at the first step of each interval
  // and holds its decision for the rest (HeldAction in policy/acting.h); 1: every step (the
  // paper's). Policies without the metadata key decide every step.
  int decision_steps = 1;
  static constexpr int kMaxDecisionSteps = 50;
  absl::Status Validate() const;
};

// Which state the agents see (SimConfig::observation).
enum class ObservationMode { kPaper, kEcoAssist };
const char* ObservationModeName(ObservationMode mode);  // "paper", "eco_assist"
// InvalidArgument naming the value and the choices for anything else.
absl::StatusOr<ObservationMode> ParseObservationMode(const std::string& name);

// The eco_assist inputs' scales and clips (see the top of this file).
inline constexpr double kGapScaleM = 100.0;
inline constexpr double kGapMaxScaled = 3.0;
inline constexpr double kClosingSpeedScaleMps = 10.0;
inline constexpr double kClosingSpeedMaxScaled = 3.0;
inline constexpr double kHeadwayScaleS = 10.0;
inline constexpr int kEcoAssistInputs = 3;

// What the vehicle reports each step. The radar fields are read in eco_assist mode only.
struct VehicleObservation {
  double speed_mps = 0.0;
  double accel_mps2 = 0.0;
  double desired_accel_mps2 = 0.0;
  int gear = 1;
  double source_torque_nm = 0.0;  // T_s
  int source_gear_change = 0;     // u_g,s
  double gap_m = 0.0;             // to the lead vehicle (Fleet::gap_m)
  double closing_speed_mps = 0.0;  // ego minus lead, > 0 closing (Fleet::closing_speed_mps)
  double time_headway_s = 0.0;     // gap / speed, capped (Fleet::time_headway_s)
  // The source's torque for the gear the truck engages when asked for change k - 1
  // (Fleet::EngagedGear, Fleet::SourceTorque): the torque the residual is added to when the
  // agent changes the gear. NaN (not filled): source_torque_nm for every change.
  double source_torque_for_change_nm[3] = {kNaN, kNaN, kNaN};
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

  double SourceTorqueFor(int gear_change) const {
    const double t = source_torque_for_change_nm[std::clamp(gear_change, -1, 1) + 1];
    return std::isnan(t) ? source_torque_nm : t;
  }
};

// The row of the RPL state that holds the source's gear change u_g,s.
inline constexpr int kSourceGearChangeRow = 5;
// The gear index (0..2) of the source's change as that row stores it.
inline int SourceGearIndex(double stored_change) {
  return std::clamp(static_cast<int>(std::lround(stored_change)), -1, 1) + 1;
}

// Inputs of the state: 4 (RL) or 6 (RPL), plus kEcoAssistInputs in eco_assist mode.
constexpr int ObservationSize(AgentKind kind, ObservationMode mode) {
  return (kind == AgentKind::kRl ? 4 : 6) +
         (mode == ObservationMode::kEcoAssist ? kEcoAssistInputs : 0);
}

// The mode whose state has `size` inputs for `kind`; InvalidArgument naming the size and the
// sizes that would fit when none does.
absl::StatusOr<ObservationMode> ObservationModeForSize(AgentKind kind, int size);

// Writes ObservationSize(kind, mode) values to `out`: the paper's state (identical in both
// modes), then in eco_assist mode gap, closing speed and headway, scaled and clipped.
template <typename Scalar>
void BuildObservation(AgentKind kind, ObservationMode mode, const ControllerConfig& c,
                      const VehicleObservation& v, Scalar* out) {
  out[0] = static_cast<Scalar>(v.speed_mps / c.speed_scale_mps);
  out[1] = static_cast<Scalar>(v.accel_mps2 / c.accel_scale_mps2);
  out[2] = static_cast<Scalar>(v.desired_accel_mps2 / c.accel_scale_mps2);
  const double mid = 0.5 * (c.num_gears + 1);
  out[3] = static_cast<Scalar>((v.gear - mid) / (mid - 1.0));
  int k = 4;
  if (kind == AgentKind::kRpl) {
    out[4] = static_cast<Scalar>(v.source_torque_nm / c.source_torque_scale_nm);
    out[5] = static_cast<Scalar>(v.source_gear_change);
    k = 6;
  }
  if (mode == ObservationMode::kEcoAssist) {
    // std::clamp passes NaN through; the fleet's values are finite.
    out[k] = static_cast<Scalar>(std::clamp(v.gap_m / kGapScaleM, 0.0, kGapMaxScaled));
    out[k + 1] = static_cast<Scalar>(std::clamp(v.closing_speed_mps / kClosingSpeedScaleMps,
                                                -kClosingSpeedMaxScaled, kClosingSpeedMaxScaled));
    out[k + 2] = static_cast<Scalar>(std::clamp(v.time_headway_s / kHeadwayScaleS, 0.0, 1.0));
  }
}

struct TruckCommand {
  double torque_nm = 0.0;
  int gear_change = 0;
};

// The command sent to the truck for an agent action (normalised torque, gear index 0..2).
//   RL:           the torque request and the gear change as they are.
//   RPL, summed:  applied change u = clamp(u_g,s + (gear - 1), -1, 1) (the paper's eq. 1).
//   RPL, prior:   applied change u = gear - 1 (the bias-free head).
// For RPL the torque is the source's torque for the gear the change engages plus the residual:
// with a zero torque residual the truck meets A_des in whatever gear the agent picks (where
// the plant is not saturated). Until the residual is switched on the source acts alone.
inline TruckCommand MixAction(AgentKind kind, GearHead head, const ControllerConfig& c,
                              const VehicleObservation& v, const HybridAction& a,
                              bool residual_active) {
  const double t = std::clamp(a.torque, -1.0, 1.0);
  const int u = a.gear - 1;
  if (kind == AgentKind::kRl) return {t * c.rl_torque_scale_nm, u};
  if (!residual_active) return {v.source_torque_nm, v.source_gear_change};
  const int applied =
      head == GearHead::kPrior ? std::clamp(u, -1, 1) : std::clamp(v.source_gear_change + u, -1, 1);
  return {v.SourceTorqueFor(applied) + t * c.rpl_torque_scale_nm, applied};
}

// The command at a later step of a decision interval (HeldAction): the decided torque held
// (RL: the request; RPL: the residual, on the source's torque for the applied gear) and the
// gear change made once: RL and an RPL decision off the source's change hold the gear (0);
// an RPL decision that followed the source's change goes on following it, as does the source
// alone before the residual is switched on.
inline TruckCommand HeldCommand(AgentKind kind, const ControllerConfig& c,
                                const VehicleObservation& v, const HybridAction& a,
                                bool residual_active, bool follows_source_gear) {
  const double t = std::clamp(a.torque, -1.0, 1.0);
  if (kind == AgentKind::kRl) return {t * c.rl_torque_scale_nm, 0};
  if (!residual_active) return {v.source_torque_nm, v.source_gear_change};
  const int applied = follows_source_gear ? v.source_gear_change : 0;
  return {v.SourceTorqueFor(applied) + t * c.rpl_torque_scale_nm, applied};
}

// The action an RPL agent stores for a step the source drove alone: no torque residual and
// the gear index that gives the source's change under `head` (summed: 1, no residual; prior:
// u_g,s + 1).
inline HybridAction SourceOnlyAction(GearHead head, int source_gear_change) {
  return {0.0, head == GearHead::kPrior ? std::clamp(source_gear_change, -1, 1) + 1 : 1};
}

}  // namespace rpl::policy

#endif  // RPL_POLICY_CONTROLLER_H_
