// One acting step of an agent for one truck: sampling (or the mode), the source-only rule
// before the residual is switched on, the mixing of policy/controller.h and the behaviour
// log-probability that goes to replay. The one acting rule of the vehicle actor (actor/),
// `rpl train` (learner/train.cc), `rpl eval` of an agent (learner/agent_eval.cc) and the
// benches: what is trained is what is deployed.
//
// The vehicle actor applies its safety envelope (actor/safety_envelope.h) to the command
// afterwards; the simulator's own arbitration (sim.safety) applies in every loop.
#ifndef RPL_POLICY_ACTING_H_
#define RPL_POLICY_ACTING_H_

#include "policy/agent_policy.h"
#include "policy/controller.h"
#include "policy/hybrid_policy.h"

namespace rpl::policy {

// The behaviour log-probability stored for a step whose action was not drawn from the policy:
// the source drove alone (the residual not yet applied), or the mode was taken. Retrace's
// trace coefficient c = lambda min(1, pi / mu) is then 0 (log rho = log pi - 1e30): a
// deterministic step cuts the trace, and its target is r + gamma V(s').
inline constexpr float kDeterministicLogProb = 1e30f;

// True for a stored log-probability that marks a deterministic step.
inline bool IsDeterministicLogProb(double log_prob) { return log_prob >= 1e29; }

// How an agent acts, without its network: what Act needs besides the distribution.
struct ActingRule {
  AgentKind kind = AgentKind::kRpl;
  GearHead gear_head = GearHead::kSummed;
  ControllerConfig controller;
  bool residual_active = true;  // RPL: the residual is applied (RL: ignored, always applied)

  static ActingRule Of(const AgentPolicy& p) {
    return {p.kind, p.head.gear_head, p.controller, p.residual_active};
  }
  bool policy_applied() const { return kind == AgentKind::kRl || residual_active; }
};

struct ActStep {
  HybridAction action;      // stored in replay (torque unclipped, gear index 0..2)
  double log_prob = kDeterministicLogProb;  // behaviour log-probability of `action`
  TruckCommand command;     // sent to the truck
};

// Truck i's step with distributions `d` (column i is truck i): the policy's sample when
// `explore` (its mode otherwise) mixed with the source, or the source alone while an RPL
// agent's residual is off. `rng` is used only when a sample is drawn.
inline ActStep Act(const ActingRule& rule, const HybridDistribution& d, int i,
                   const VehicleObservation& v, bool explore, PolicyRng& rng) {
  ActStep s;
  if (!rule.policy_applied()) {
    s.action = SourceOnlyAction(rule.gear_head, v.source_gear_change);
    s.command = {v.source_torque_nm, v.source_gear_change};
    return s;
  }
  if (explore) {
    s.action = Sample(d, i, rng);
    s.log_prob = d.LogProb(i, s.action.torque, s.action.gear);
  } else {
    s.action = Mode(d, i);
  }
  s.command = MixAction(rule.kind, rule.gear_head, rule.controller, v, s.action, true);
  return s;
}

}  // namespace rpl::policy

#endif  // RPL_POLICY_ACTING_H_
