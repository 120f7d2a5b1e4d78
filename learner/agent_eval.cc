#include "learner/agent_eval.h"

#include <cstdlib>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace rpl::learner {
namespace {

absl::StatusOr<double> MetaNumber(const policy::WeightSet& w, const std::string& key) {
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

policy::WeightSet PolicyToWeights(const AgentPolicy& p, uint64_t version) {
  policy::WeightSet w;
  w.version = version;
  w.networks["actor"] = p.actor;
  w.metadata["agent"] = policy::AgentKindName(p.kind);
  w.metadata["residual_active"] = p.residual_active ? "1" : "0";
  w.metadata["rl_torque_scale_nm"] = absl::StrCat(p.controller.rl_torque_scale_nm);
  w.metadata["rpl_torque_scale_nm"] = absl::StrCat(p.controller.rpl_torque_scale_nm);
  w.metadata["speed_scale_mps"] = absl::StrCat(p.controller.speed_scale_mps);
  w.metadata["accel_scale_mps2"] = absl::StrCat(p.controller.accel_scale_mps2);
  w.metadata["source_torque_scale_nm"] = absl::StrCat(p.controller.source_torque_scale_nm);
  w.metadata["num_gears"] = absl::StrCat(p.controller.num_gears);
  w.metadata["min_std"] = absl::StrCat(p.head.min_std);
  w.metadata["max_std"] = absl::StrCat(p.head.max_std);
  return w;
}

absl::StatusOr<AgentPolicy> PolicyFromWeights(const policy::WeightSet& w) {
  AgentPolicy p;
  auto agent = w.metadata.find("agent");
  if (agent == w.metadata.end()) {
    return absl::InvalidArgumentError("policy weights lack metadata 'agent'");
  }
  ASSIGN_OR_RETURN(p.kind, policy::ParseAgentKind(agent->second));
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
  ASSIGN_OR_RETURN(p.head.min_std, MetaNumber(w, "min_std"));
  ASSIGN_OR_RETURN(p.head.max_std, MetaNumber(w, "max_std"));
  RETURN_IF_ERROR(p.controller.Validate());
  RETURN_IF_ERROR(p.head.Validate());
  if (p.actor.input_size() != policy::ObservationSize(p.kind) ||
      p.actor.output_size() != policy::kHeadSize) {
    return absl::InvalidArgumentError(absl::StrCat(
        "actor ", p.actor.ArchitectureString(), " does not fit a ", policy::AgentKindName(p.kind),
        " policy (", policy::ObservationSize(p.kind), " inputs, ", policy::kHeadSize,
        " outputs)"));
  }
  return p;
}

absl::StatusOr<AgentPolicy> LoadAgentPolicy(const std::string& path) {
  ASSIGN_OR_RETURN(policy::WeightSet w, policy::LoadWeights(path));
  auto p = PolicyFromWeights(w);
  if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", p.status().message()));
  return p;
}

policy::HybridDistribution ActionDistributions(const AgentPolicy& agent,
                                               const Eigen::Ref<const Eigen::MatrixXf>& obs) {
  Eigen::MatrixXd raw = agent.actor.Predict(obs).cast<double>();
  return policy::MakeDistribution(raw, agent.head);
}

absl::StatusOr<fleet_sim::EvalResult> EvaluateAgent(const fleet_sim::SimConfig& sim,
                                                    const AgentPolicy& agent,
                                                    const fleet_sim::EvalOptions& options) {
  using namespace fleet_sim;
  if (options.runs < 1) return absl::InvalidArgumentError("runs must be >= 1");
  ASSIGN_OR_RETURN(DriveCycle cycle, ResolveCycle(options.cycle, sim.vehicle.max_road_speed_kmh / 3.6));
  const double cycle_km = cycle.DistanceM() / 1000.0;
  ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(sim, {cycle}));
  if (world->num_gears() != agent.controller.num_gears) {
    return absl::InvalidArgumentError(absl::StrCat("the policy was trained for ",
                                                   agent.controller.num_gears,
                                                   " gears, this truck has ", world->num_gears()));
  }
  Fleet fleet(world, MakeFleetSpecs(sim, options.runs, 1, options.seed, options.noise), false);
  const int n = fleet.size();
  const int os = policy::ObservationSize(agent.kind);
  std::vector<double> src_torque(n), torque(n);
  std::vector<int> src_gear(n), gear(n);
  std::vector<policy::VehicleObservation> vobs(n);
  Eigen::MatrixXf obs(os, n);
  StepOutputs out;
  std::vector<EpisodeMetrics> per_run(n);
  while (!fleet.all_finished()) {
    fleet.SourceActions(src_torque.data(), src_gear.data());
    for (int i = 0; i < n; ++i) {
      vobs[i] = {fleet.speed_mps(i),      fleet.accel_mps2(i), fleet.desired_accel_mps2(i),
                 fleet.gear(i),           src_torque[i],       src_gear[i]};
      policy::BuildObservation(agent.kind, agent.controller, vobs[i], obs.col(i).data());
    }
    policy::HybridDistribution d = ActionDistributions(agent, obs);
    for (int i = 0; i < n; ++i) {
      policy::TruckCommand c = policy::MixAction(agent.kind, agent.controller, vobs[i],
                                                 policy::Mode(d, i), agent.residual_active);
      torque[i] = c.torque_nm;
      gear[i] = c.gear_change;
    }
    fleet.Step(torque.data(), gear.data(), &out);
    for (auto& [i, m] : fleet.TakeFinished()) per_run[i] = m;
  }
  return Summarize(options.cycle, policy::AgentKindName(agent.kind), cycle_km,
                   std::move(per_run));
}

}  // namespace rpl::learner
