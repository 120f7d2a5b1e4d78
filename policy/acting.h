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

// One truck's decision interval (ControllerConfig::decision_steps plant steps): the decision
// taken at its first step, the command at each step (HeldCommand after the first), and what
// replay stores for it as one transition: the decision's state and action, the sum of its
// steps' rewards and the product of their discounts, g^k (0 once a step was terminal). The
// sum is not discounted within the interval (an SMDP transition whose reward arrives at its
// start; at g 0.99 and k 5 the two differ by under 2 %), so that a vehicle can report it without
// knowing the learner's g. With decision_steps 1 this is the per-step transition.
class HeldAction {
 public:
  // True when the next step starts a new interval (a decision is due).
  bool due() const { return left_ <= 0; }
  // True while a decision's transition has steps not yet written to replay.
  bool pending() const { return steps_ > 0; }

  // Starts an interval of `steps` steps with decision `s`, taken in state `v`.
  void Start(const ActStep& s, const VehicleObservation& v, int steps) {
    step_ = s;
    left_ = steps;
    steps_ = 0;
    first_ = true;
    follows_source_gear_ = s.command.gear_change == v.source_gear_change;
    reward_ = 0.0;
    discount_ = 1.0;
  }

  // The command for this step of the interval, in state `v`.
  TruckCommand Command(const ActingRule& rule, const VehicleObservation& v) const {
    if (first_) return step_.command;
    return HeldCommand(rule.kind, rule.controller, v, step_.action, rule.policy_applied(),
                       follows_source_gear_);
  }

  // After the plant step: its reward and discount (0 at a terminal step).
  void Record(double reward, double discount) {
    reward_ += reward;
    discount_ *= discount;
    first_ = false;
    --left_;
    ++steps_;
  }

  // Ends the interval early (the truck's run ended).
  void Cut() { left_ = 0; }

  // The decision and its transition; Take() marks it written.
  const ActStep& decision() const { return step_; }
  double reward() const { return reward_; }
  double discount() const { return discount_; }
  int steps() const { return steps_; }
  void Take() { steps_ = 0; }

 private:
  ActStep step_;
  int left_ = 0;
  int steps_ = 0;
  bool first_ = false;
  bool follows_source_gear_ = true;
  double reward_ = 0.0;
  double discount_ = 1.0;
};

}  // namespace rpl::policy

#endif  // RPL_POLICY_ACTING_H_
