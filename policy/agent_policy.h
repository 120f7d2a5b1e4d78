// A deployable policy: the actor network, the controller settings and distribution head it was
// trained with, and the residual gate; its weight-set form (the policy file, the policy API's
// payload) and the batched forward pass. Shared by the vehicles (actor/) and the learner, so
// that both read and run a policy the same way.
#ifndef RPL_POLICY_AGENT_POLICY_H_
#define RPL_POLICY_AGENT_POLICY_H_

#include <cstdint>
#include <string>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "policy/controller.h"
#include "policy/hybrid_policy.h"
#include "policy/mlp.h"
#include "policy/weights.h"

namespace rpl::policy {

// A deployable policy: the actor network and how to use it.
//
// The observation mode is not stored apart: the actor's input size says it (4 / 6 inputs:
// paper, 7 / 9: eco_assist; policy/controller.h), so that policy files written before the
// eco_assist state still load, as paper policies.
struct AgentPolicy {
  AgentKind kind = AgentKind::kRpl;
  Mlp actor;
  ControllerConfig controller;
  HybridPolicyOptions head;
  bool residual_active = true;  // RPL: apply the residual (false: the source alone)

  // The state the actor reads, from its input size. Meaningful for a policy whose input size
  // fits its kind (PolicyFromWeights checks that); kPaper otherwise.
  ObservationMode observation() const;
};

// OK when `p` reads the `expected` state; otherwise InvalidArgument naming both, e.g. "the
// policy reads the paper state (6 inputs), the sim config's observation is eco_assist (9
// inputs)". Callers prefix where the policy came from.
absl::Status CheckPolicyObservation(const AgentPolicy& p, ObservationMode expected);

// The policy as a weight set ("actor" plus metadata) and back. The inverse names what is
// missing or malformed, and refuses an actor whose input size fits neither state of its kind.
WeightSet PolicyToWeights(const AgentPolicy& p, uint64_t version);
absl::StatusOr<AgentPolicy> PolicyFromWeights(const WeightSet& w);
absl::StatusOr<AgentPolicy> LoadAgentPolicy(const std::string& path);

// The agent's action distributions for a batch of states (ObservationSize(kind, observation())
// x B, one state per column, as BuildObservation writes them): one forward pass of the actor
// network.
// With the bias-free gear head the logits carry the source prior (HybridPolicyOptions).
HybridDistribution ActionDistributions(const AgentPolicy& agent,
                                       const Eigen::Ref<const Eigen::MatrixXf>& obs);

// AddSourceGearPrior with each column's source gear change read from an RPL state batch
// (row kSourceGearChangeRow of `obs`).
void AddSourceGearPriorFromObs(const HybridPolicyOptions& head,
                               const Eigen::Ref<const Eigen::MatrixXf>& obs,
                               Eigen::Ref<Eigen::MatrixXd> raw);

}  // namespace rpl::policy

// The names these had when they lived in learner/agent_eval.h.
namespace rpl::learner {
using policy::ActionDistributions;
using policy::AgentPolicy;
using policy::LoadAgentPolicy;
using policy::PolicyFromWeights;
using policy::PolicyToWeights;
}  // namespace rpl::learner

#endif  // RPL_POLICY_AGENT_POLICY_H_
