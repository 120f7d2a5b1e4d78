// Table 2 rows for a learned policy: N runs of a cycle in one batched Fleet, actions from the
// policy's mode (the paper's evaluation) or sampled. The policy type itself (AgentPolicy, its
// weight-set form, the batched forward pass) is policy/agent_policy.h.
#ifndef RPL_LEARNER_AGENT_EVAL_H_
#define RPL_LEARNER_AGENT_EVAL_H_

#include <string>

#include "absl/status/statusor.h"
#include "fleet_sim/eval.h"
#include "policy/agent_policy.h"

namespace rpl::learner {

// Runs `options.runs` runs (options.policy is ignored) with the agent's mode actions, or with
// actions drawn from it when options.sample_actions.
absl::StatusOr<fleet_sim::EvalResult> EvaluateAgent(const fleet_sim::SimConfig& sim,
                                                    const AgentPolicy& agent,
                                                    const fleet_sim::EvalOptions& options);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_AGENT_EVAL_H_
