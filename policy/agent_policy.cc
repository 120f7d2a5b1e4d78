#include "policy/agent_policy.h"

#include <cmath>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace rpl::policy {
namespace {

absl::StatusOr<double> MetaNumber(const WeightSet& w, const std::string& key) {
  auto it = w.metadata.find(key);
  if (it == w.metadata.end()) {
    return absl::InvalidArgumentError(absl::StrCat("policy weights lack metadata '", key, "'"));
  }
  double v;
  if (!absl::SimpleAtod(it->second, &v)) {
    return absl::InvalidArgumentError(
        absl::StrCat("policy metadata '", key, "' = '", it->second, "' is not a number"));
  }
  return v;
}

}  // namespace

ObservationMode AgentPolicy::observation() const {
  auto mode = ObservationModeForSize(kind, actor.input_size());
  return mode.ok() ? *mode : ObservationMode::kPaper;
}

absl::Status CheckPolicyObservation(const AgentPolicy& p, ObservationMode expected) {
  const ObservationMode mode = p.observation();
  if (mode == expected) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      "the policy reads the ", ObservationModeName(mode), " state (", p.actor.input_size(),
      " inputs), the sim config's observation is ", ObservationModeName(expected), " (",
      ObservationSize(p.kind, expected), " inputs)"));
}

WeightSet PolicyToWeights(const AgentPolicy& p, uint64_t version) {
  WeightSet w;
  w.version = version;
  w.networks["actor"] = p.actor;
  w.metadata["agent"] = AgentKindName(p.kind);
  w.metadata["residual_active"] = std::string(p.residual_active ? "1" : "0");
  w.metadata["rl_torque_scale_nm"] = absl::StrCat(p.controller.rl_torque_scale_nm);
  w.metadata["rpl_torque_scale_nm"] = absl::StrCat(p.controller.rpl_torque_scale_nm);
  w.metadata["speed_scale_mps"] = absl::StrCat(p.controller.speed_scale_mps);
  w.metadata["accel_scale_mps2"] = absl::StrCat(p.controller.accel_scale_mps2);
  w.metadata["source_torque_scale_nm"] = absl::StrCat(p.controller.source_torque_scale_nm);
  w.metadata["num_gears"] = absl::StrCat(p.controller.num_gears);
  w.metadata["decision_steps"] = absl::StrCat(p.controller.decision_steps);
  w.metadata["min_std"] = absl::StrCat(p.head.min_std);
  w.metadata["max_std"] = absl::StrCat(p.head.max_std);
  w.metadata["gear_residual"] = GearHeadName(p.head.gear_head);
  w.metadata["source_gear_logit"] = absl::StrCat(p.head.source_gear_logit);
  return w;
}

absl::StatusOr<AgentPolicy> PolicyFromWeights(const WeightSet& w) {
  AgentPolicy p;
  auto agent = w.metadata.find("agent");
  if (agent == w.metadata.end()) {
    return absl::InvalidArgumentError("policy weights lack metadata 'agent'");
  }
  ASSIGN_OR_RETURN(p.kind, ParseAgentKind(agent->second));
  auto net = w.networks.find("actor");
  if (net == w.networks.end()) return absl::InvalidArgumentError("policy weights lack 'actor'");
  p.actor = net->second;
  ASSIGN_OR_RETURN(double active, MetaNumber(w, "residual_active"));
  p.residual_active = active != 0.0;
  ASSIGN_OR_RETURN(p.controller.rl_torque_scale_nm, MetaNumber(w, "rl_torque_scale_nm"));
  ASSIGN_OR_RETURN(p.controller.rpl_torque_scale_nm, MetaNumber(w, "rpl_torque_scale_nm"));
  ASSIGN_OR_RETURN(p.controller.speed_scale_mps, MetaNumber(w, "speed_scale_mps"));
  ASSIGN_OR_RETURN(p.controller.accel_scale_mps2, MetaNumber(w, "accel_scale_mps2"));
  ASSIGN_OR_RETURN(p.controller.source_torque_scale_nm, MetaNumber(w, "source_torque_scale_nm"));
  ASSIGN_OR_RETURN(double gears, MetaNumber(w, "num_gears"));
  p.controller.num_gears = static_cast<int>(gears);
  // Policies written before the decision interval decide every plant step.
  if (w.metadata.count("decision_steps")) {
    ASSIGN_OR_RETURN(double k, MetaNumber(w, "decision_steps"));
    if (!(k >= 1 && k <= ControllerConfig::kMaxDecisionSteps) || k != std::floor(k)) {
      return absl::InvalidArgumentError(
          absl::StrCat("policy metadata 'decision_steps' = ", w.metadata.at("decision_steps"),
                       " is not a whole number in [1, ", ControllerConfig::kMaxDecisionSteps, "]"));
    }
    p.controller.decision_steps = static_cast<int>(k);
  }
  ASSIGN_OR_RETURN(p.head.min_std, MetaNumber(w, "min_std"));
  ASSIGN_OR_RETURN(p.head.max_std, MetaNumber(w, "max_std"));
  // Policies written before the bias-free gear head are the paper's summed residual.
  p.head.gear_head = GearHead::kSummed;
  if (auto head = w.metadata.find("gear_residual"); head != w.metadata.end()) {
    ASSIGN_OR_RETURN(p.head.gear_head, ParseGearHead(head->second));
    ASSIGN_OR_RETURN(p.head.source_gear_logit, MetaNumber(w, "source_gear_logit"));
  }
  RETURN_IF_ERROR(p.controller.Validate());
  RETURN_IF_ERROR(p.head.Validate());
  if (!ObservationModeForSize(p.kind, p.actor.input_size()).ok() ||
      p.actor.output_size() != kHeadSize) {
    return absl::InvalidArgumentError(absl::StrCat(
        "actor ", p.actor.ArchitectureString(), " does not fit a ", AgentKindName(p.kind),
        " policy (", ObservationSize(p.kind, ObservationMode::kPaper), " inputs: paper state, or ",
        ObservationSize(p.kind, ObservationMode::kEcoAssist), ": eco_assist; ", kHeadSize,
        " outputs)"));
  }
  return p;
}

absl::StatusOr<AgentPolicy> LoadAgentPolicy(const std::string& path) {
  ASSIGN_OR_RETURN(WeightSet w, LoadWeights(path));
  auto p = PolicyFromWeights(w);
  if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", p.status().message()));
  return p;
}

void AddSourceGearPriorFromObs(const HybridPolicyOptions& head,
                               const Eigen::Ref<const Eigen::MatrixXf>& obs,
                               Eigen::Ref<Eigen::MatrixXd> raw) {
  if (head.gear_head != GearHead::kPrior) return;
  std::vector<int> src(obs.cols());
  for (Eigen::Index i = 0; i < obs.cols(); ++i) {
    src[i] = SourceGearIndex(obs(kSourceGearChangeRow, i));
  }
  AddSourceGearPrior(head, src.data(), raw);
}

HybridDistribution ActionDistributions(const AgentPolicy& agent,
                                       const Eigen::Ref<const Eigen::MatrixXf>& obs) {
  Eigen::MatrixXd raw = agent.actor.Predict(obs).cast<double>();
  if (agent.kind == AgentKind::kRpl) AddSourceGearPriorFromObs(agent.head, obs, raw);
  return MakeDistribution(raw, agent.head);
}

}  // namespace rpl::policy
