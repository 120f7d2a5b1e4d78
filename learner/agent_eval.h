// Table 2 rows for a learned policy: N runs of a cycle in one batched Fleet, actions from the
// policy's mode (the paper's evaluation) or sampled.
#ifndef RPL_LEARNER_AGENT_EVAL_H_
#define RPL_LEARNER_AGENT_EVAL_H_

#include <string>

#include "absl/status/statusor.h"
#include "fleet_sim/eval.h"
#include "policy/controller.h"
#include "policy/hybrid_policy.h"
#include "policy/mlp.h"
#include "policy/weights.h"

namespace rpl::learner {

// A deployable policy: the actor network and how to use it.
struct AgentPolicy {
  policy::AgentKind kind = policy::AgentKind::kRpl;
  policy::Mlp actor;
  policy::ControllerConfig controller;
  policy::HybridPolicyOptions head;
  bool residual_active = true;  // RPL: apply the residual (false: the source alone)
};

// The policy as a weight set ("actor" plus metadata) and back. The inverse names what is
// missing or malformed.
policy::WeightSet PolicyToWeights(const AgentPolicy& p, uint64_t version);
absl::StatusOr<AgentPolicy> PolicyFromWeights(const policy::WeightSet& w);
absl::StatusOr<AgentPolicy> LoadAgentPolicy(const std::string& path);

// The agent's action distributions for a batch of states (ObservationSize(kind) x B, one state
// per column, as BuildObservation writes them): one forward pass of the actor network.
policy::HybridDistribution ActionDistributions(const AgentPolicy& agent,
                                               const Eigen::Ref<const Eigen::MatrixXf>& obs);

// Runs `options.runs` runs (options.policy is ignored) with the agent's mode actions.
absl::StatusOr<fleet_sim::EvalResult> EvaluateAgent(const fleet_sim::SimConfig& sim,
                                                    const AgentPolicy& agent,
                                                    const fleet_sim::EvalOptions& options);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_AGENT_EVAL_H_
