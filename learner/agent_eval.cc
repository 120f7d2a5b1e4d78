#include "learner/agent_eval.h"

#include <cstdlib>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "fleet_sim/trace.h"
#include "policy/acting.h"
#include "policy/fleet_observation.h"

namespace rpl::learner {

absl::StatusOr<fleet_sim::EvalResult> EvaluateAgent(const fleet_sim::SimConfig& sim,
                                                    const AgentPolicy& agent,
                                                    const fleet_sim::EvalOptions& options) {
  using namespace fleet_sim;
  if (options.runs < 1) return absl::InvalidArgumentError("runs must be >= 1");
  ASSIGN_OR_RETURN(DriveCycle cycle,
                   ResolveCycle(options.cycle, sim.vehicle.max_road_speed_kmh / 3.6));
  const double cycle_km = cycle.DistanceM() / 1000.0;
  ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(sim, {cycle}));
  if (world->num_gears() != agent.controller.num_gears) {
    return absl::InvalidArgumentError(absl::StrCat("the policy was trained for ",
                                                   agent.controller.num_gears,
                                                   " gears, this truck has ", world->num_gears()));
  }
  ASSIGN_OR_RETURN(const policy::ObservationMode mode,
                   policy::ParseObservationMode(sim.observation));
  RETURN_IF_ERROR(policy::CheckPolicyObservation(agent, mode));
  Fleet fleet(world, MakeFleetSpecs(sim, options.runs, 1, options.seed, options.noise), false);
  const int n = fleet.size();
  const int os = policy::ObservationSize(agent.kind, mode);
  std::vector<double> src_torque(n), torque(n);
  std::vector<int> src_gear(n), gear(n);
  std::vector<policy::VehicleObservation> vobs(n);
  Eigen::MatrixXf obs(os, n);
  StepOutputs out;
  std::vector<EpisodeMetrics> per_run(n);
  const policy::ActingRule rule = policy::ActingRule::Of(agent);
  // Sampled actions draw from their own stream, so that the lead's noise stays that of the
  // mode's runs with the same seed.
  policy::PolicyRng rng(options.seed * 0x9E3779B97F4A7C15ull + 17);
  int64_t steps = 0, off_source = 0;
  TraceWriter trace;
  if (!options.trace_path.empty()) RETURN_IF_ERROR(trace.Open(options.trace_path));
  // The policy's decision interval, as the vehicles drive it (policy/acting.h HeldAction).
  std::vector<policy::HeldAction> held(n);
  while (!fleet.all_finished()) {
    fleet.SourceActions(src_torque.data(), src_gear.data());
    bool any_due = false;
    for (int i = 0; i < n; ++i) {
      vobs[i] = policy::ObserveVehicle(fleet, i, src_torque[i], src_gear[i]);
      if (!held[i].due()) continue;
      policy::BuildObservation(agent.kind, mode, agent.controller, vobs[i], obs.col(i).data());
      any_due = true;
    }
    std::optional<policy::HybridDistribution> d;
    if (any_due) d = ActionDistributions(agent, obs);
    for (int i = 0; i < n; ++i) {
      // The mode (the paper's evaluation: no random draw is made), or a draw.
      if (held[i].due()) {
        held[i].Start(policy::Act(rule, *d, i, vobs[i], options.sample_actions, rng), vobs[i],
                      agent.controller.decision_steps);
      }
      const policy::TruckCommand cmd = held[i].Command(rule, vobs[i]);
      torque[i] = cmd.torque_nm;
      gear[i] = cmd.gear_change;
      if (!fleet.finished(i)) {
        ++steps;
        if (fleet.EngagedGear(i, gear[i]) != fleet.EngagedGear(i, src_gear[i])) ++off_source;
      }
    }
    const double a_des0 = fleet.desired_accel_mps2(0);
    const bool tracing = trace.is_open() && !fleet.finished(0);
    fleet.Step(torque.data(), gear.data(), &out);
    if (tracing) trace.Write(fleet, 0, a_des0, out);
    for (int i = 0; i < n; ++i) held[i].Record(0.0, 1.0);  // only the interval's count
    for (auto& [i, m] : fleet.TakeFinished()) per_run[i] = m;
  }
  if (trace.is_open()) RETURN_IF_ERROR(trace.Close());
  EvalResult r =
      Summarize(options.cycle, policy::AgentKindName(agent.kind), cycle_km, std::move(per_run));
  r.gear_off_source_share = steps > 0 ? double(off_source) / steps : 0.0;
  return r;
}

}  // namespace rpl::learner
