#include "learner/train.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "common/atomic_dir.h"
#include "common/atomic_file.h"
#include "common/status_macros.h"
#include "common/yaml_config.h"
#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "learner/agent_eval.h"
#include "learner/learner_core.h"
#include "policy/acting.h"
#include "policy/fleet_observation.h"
#include "replay/sequence_adder.h"
#include "replay/step_layout.h"
#include "replay/table.h"

namespace rpl::learner {

const char kCurveHeader[] =
    "cycle,updates,eval_mpg,eval_accel_rmse,eval_shifts,eval_mean_reward,residual_active,"
    "train_mpg,critic_loss,temperature,wall_s,gate_statistic,alpha_mean,alpha_std,alpha_gear,"
    "kl_mean,kl_std,kl_gear,gear_entropy,eval_gear_off_source,eval_corridor_s,eval_collisions,"
    "train_mean_reward";

namespace {

namespace fs = std::filesystem;

struct TrainerState {
  int next_cycle = 1;
  bool residual_active = false;
  double critic_loss_ema = -1.0;  // < 0: no update yet
  uint64_t rng_state = 0;
  int best_cycle = 0;  // 0: none selected yet
  double best_mpg = 0.0;
};

absl::Status SaveTrainerState(const std::string& path, const TrainerState& s) {
  std::ostringstream out;
  out.precision(17);
  out << "next_cycle " << s.next_cycle << "\nresidual_active " << s.residual_active
      << "\ncritic_loss_ema " << s.critic_loss_ema << "\nrng_state " << s.rng_state
      << "\nbest_cycle " << s.best_cycle << "\nbest_mpg " << s.best_mpg << "\n";
  return WriteFileAtomically(path, out.str());
}

absl::StatusOr<TrainerState> LoadTrainerState(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  TrainerState s;
  std::string key;
  int seen = 0;
  while (in >> key) {
    if (key == "next_cycle") {
      in >> s.next_cycle;
    } else if (key == "residual_active") {
      in >> s.residual_active;
    } else if (key == "critic_loss_ema") {
      in >> s.critic_loss_ema;
    } else if (key == "rng_state") {
      in >> s.rng_state;
    } else if (key == "best_cycle") {
      in >> s.best_cycle;
    } else if (key == "best_mpg") {
      in >> s.best_mpg;
    } else {
      return absl::InvalidArgumentError(absl::StrCat(path, ": unknown entry '", key, "'"));
    }
    if (!in) return absl::InvalidArgumentError(absl::StrCat(path, ": bad value for '", key, "'"));
    ++seen;
  }
  if (seen != 6 || s.next_cycle < 1 || s.best_cycle < 0 || s.best_cycle >= s.next_cycle) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": incomplete trainer state"));
  }
  return s;
}

std::string Row(const CurveRow& r) {
  char buf[1024];
  std::snprintf(buf, sizeof(buf),
                "%d,%lld,%.6f,%.6f,%.1f,%.6f,%d,%.6f,%.6g,%.6g,%.2f,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,"
                "%.6g,%.6g,%.6f,%.2f,%d,%.6f",
                r.cycle, static_cast<long long>(r.updates), r.eval_mpg, r.eval_accel_rmse,
                r.eval_shifts, r.eval_mean_reward, r.residual_active ? 1 : 0, r.train_mpg,
                r.critic_loss, r.temperature, r.wall_s, r.gate_statistic, r.alpha_mean, r.alpha_std,
                r.alpha_gear, r.kl_mean, r.kl_std, r.kl_gear, r.gear_entropy,
                r.eval_gear_off_source, r.eval_corridor_s, r.eval_collisions, r.train_mean_reward);
  return buf;
}

// Rows grouped per cycle: the baseline first, then the agents.
std::string Table2Markdown(const std::vector<std::vector<fleet_sim::EvalResult>>& groups) {
  std::ostringstream md;
  md << "| cycle | policy | runs | MPG | vs baseline | accel RMSE (m/s^2) | shifts | "
        "travel time (s) |\n|---|---|---|---|---|---|---|---|\n";
  char buf[512];
  for (const auto& group : groups) {
    const fleet_sim::EvalResult& base = group.front();
    for (const auto& r : group) {
      double diff = 100.0 * (r.mpg_mean / base.mpg_mean - 1.0);
      std::snprintf(buf, sizeof(buf),
                    "| %s | %s | %d | %.3f ± %.3f | %+.2f %% | %.3f | %.1f | %.1f |\n",
                    r.cycle.c_str(), r.policy.c_str(), r.runs, r.mpg_mean, r.mpg_std, diff,
                    r.accel_rmse, r.shifts_mean, r.travel_time_s_mean);
      md << buf;
    }
  }
  return md.str();
}

std::string RowJson(const fleet_sim::EvalResult& r) {
  char buf[1024];
  std::snprintf(
      buf, sizeof(buf),
      "{\"cycle\":\"%s\",\"policy\":\"%s\",\"runs\":%d,\"mpg_mean\":%.6f,\"mpg_std\":%.6f,"
      "\"accel_rmse\":%.6f,\"shifts_mean\":%.3f,\"travel_time_s_mean\":%.3f,"
      "\"distance_km_mean\":%.6f,\"fuel_kg_mean\":%.6f,\"collisions\":%d,"
      "\"corridor_violation_s\":%.3f,\"mean_reward\":%.6f,"
      "\"gear_off_source_share\":%.6f}",
      r.cycle.c_str(), r.policy.c_str(), r.runs, r.mpg_mean, r.mpg_std, r.accel_rmse, r.shifts_mean,
      r.travel_time_s_mean, r.distance_km_mean, r.fuel_kg_mean, r.collisions,
      r.corridor_violation_s, r.mean_reward, r.gear_off_source_share);
  return buf;
}

}  // namespace

std::string PolicyVersionsDir(const std::string& out_dir) { return out_dir + "/policy_versions"; }

absl::Status RunTraining(const TrainConfig& config, const std::string& out_dir, bool resume,
                         const std::function<void(const CurveRow&)>& progress) {
  return RunTraining(config, out_dir, resume, progress, TrainHooks{});
}

namespace {

using namespace fleet_sim;

// One `rpl train` run: what RunTraining sets up once, then drives cycle by cycle.
class Trainer {
 public:
  Trainer(const TrainConfig& config, const std::string& out_dir, const TrainHooks& hooks)
      : config_(config),
        out_dir_(out_dir),
        hooks_(hooks),
        ckpt_(out_dir + "/checkpoint"),
        curve_path_(out_dir + "/curve.csv") {}

  // The store, the learner, the replay table and the trainer state (from the checkpoint with
  // `resume`), the curve file, the source's evaluation.
  absl::Status SetUp(bool resume);
  // The cycles left; Cancelled after a stop request (checkpoint written).
  absl::Status Train(const std::function<void(const CurveRow&)>& progress);
  // Table 2: the baseline, the final and the selected policy on each final cycle, noisy runs.
  absl::Status WriteTable2();

 private:
  // What the training drives of one cycle measured.
  struct DriveStats {
    double mpg_sum = 0.0;
    int runs = 0;
    double reward_sum = 0.0;  // over every truck's plant steps
    int64_t steps = 0;
  };
  // The trucks of `cycle` drive the training route; the learner updates on the way.
  absl::StatusOr<DriveStats> Drive(int cycle);
  // The noise-free runs every cycle's evaluation and the source's are made on.
  EvalOptions EvalRuns() const {
    EvalOptions eo;
    eo.cycle = config_.eval_cycle;
    eo.runs = config_.eval_runs;
    eo.noise = false;
    return eo;
  }
  // The paper's ratio per truck: updates every learn_every_steps of each truck's steps.
  absl::Status LearnWhenDue();
  // Evaluates, appends the curve row, writes the policies and the checkpoint when due (and
  // when a stop was asked for, which *stopping says).
  absl::StatusOr<CurveRow> EndCycle(int cycle, const DriveStats& drives, bool* stopping);

  const TrainConfig& config_;
  const std::string out_dir_;
  const TrainHooks& hooks_;
  const std::string ckpt_, curve_path_;
  std::unique_ptr<PolicyStore> own_store_;
  policy::AgentKind kind_ = policy::AgentKind::kRpl;
  policy::ObservationMode mode_ = policy::ObservationMode::kPaper;
  MpoConfig mpo_;
  policy::ControllerConfig controller_;
  std::shared_ptr<const World> world_;
  std::unique_ptr<LearnerCore> core_;
  MpoLearner* learner_ = nullptr;
  ResidualGate* gate_ = nullptr;
  StepLayout layout_{0};
  std::unique_ptr<replay::Table> table_;
  TrainerState state_;
  policy::PolicyRng rng_{0};
  int seq_per_batch_ = 0;
  EvalResult source_eval_;
  std::chrono::steady_clock::time_point start_;
  UpdateStats last_;
  int64_t steps_ = 0;  // every truck's steps, for the paper's learn_every_steps per truck
};

absl::Status Trainer::SetUp(bool resume) {
  std::error_code ec;
  fs::create_directories(out_dir_, ec);
  if (ec)
    return absl::InvalidArgumentError(absl::StrCat(out_dir_, ": cannot create: ", ec.message()));
  // The store that published versions go to (publishing off: none).
  PolicyStore* store = nullptr;
  if (config_.publish_every_updates > 0) {
    store = hooks_.store;
    if (store == nullptr) {
      ASSIGN_OR_RETURN(own_store_, PolicyStore::Open({.directory = PolicyVersionsDir(out_dir_)}));
      store = own_store_.get();
    }
  }
  kind_ = config_.agent;
  ASSIGN_OR_RETURN(mode_, policy::ParseObservationMode(config_.sim.observation));
  mpo_ = config_.mpo;
  mpo_.seed = config_.seed;
  ASSIGN_OR_RETURN(DriveCycle train_cycle,
                   ResolveCycle(config_.train_cycle, config_.sim.vehicle.max_road_speed_kmh / 3.6));
  ASSIGN_OR_RETURN(world_, World::Create(config_.sim, {train_cycle}));
  controller_ = config_.controller;
  controller_.num_gears = world_->num_gears();
  // The learner, its residual gate and publishing: shared with rpl-learner.
  ASSIGN_OR_RETURN(core_,
                   LearnerCore::Create({.agent = kind_,
                                        .observation = mode_,
                                        .controller = controller_,
                                        .mpo = mpo_,
                                        .gate = config_.gate,
                                        .store = store,
                                        .publish_every_updates = config_.publish_every_updates}));
  learner_ = &core_->learner();
  gate_ = &core_->gate();
  layout_ = learner_->layout();

  replay::TableOptions topt;
  topt.max_size = config_.replay_max_sequences;
  topt.spec = {config_.sequence_length, layout_.width()};
  topt.rate_limiter.min_size_to_sample = config_.min_replay_sequences;
  topt.seed = config_.seed;

  state_.rng_state = config_.seed * 0x9E3779B97F4A7C15ULL + 5;
  // A checkpoint interrupted by a crash leaves checkpoint.next beside a complete checkpoint/.
  ASSIGN_OR_RETURN(const std::string recovered, RecoverDirectory(ckpt_));
  if (!recovered.empty()) {
    if (hooks_.log) {
      hooks_.log(recovered);
    } else {
      std::fprintf(stderr, "rpl train: %s\n", recovered.c_str());
    }
  }
  const bool have_ckpt = fs::exists(ckpt_ + "/trainer_state.txt");
  if (resume && have_ckpt) {
    ASSIGN_OR_RETURN(state_, LoadTrainerState(ckpt_ + "/trainer_state.txt"));
    RETURN_IF_ERROR(learner_->Restore(ckpt_));
    gate_->Restore(state_.residual_active, state_.critic_loss_ema);
    ASSIGN_OR_RETURN(table_, replay::Table::Load(ckpt_ + "/replay.rplr", topt));
    // Keep the curve rows of the cycles the checkpoint covers.
    std::ifstream in(curve_path_);
    std::vector<std::string> keep;
    std::string line;
    while (std::getline(in, line)) {
      if (keep.empty() || std::atoi(line.c_str()) < state_.next_cycle) keep.push_back(line);
    }
    std::ofstream out(curve_path_, std::ios::trunc);
    for (const auto& l : keep) out << l << "\n";
  } else {
    ASSIGN_OR_RETURN(table_, replay::Table::Create(topt));
    std::ofstream out(curve_path_, std::ios::trunc);
    out << kCurveHeader << "\n";
    if (!out) return absl::InvalidArgumentError(absl::StrCat(curve_path_, ": cannot write"));
  }
  rng_.set_state(state_.rng_state);
  seq_per_batch_ =
      (config_.batch_transitions + config_.sequence_length - 2) / (config_.sequence_length - 1);
  // The source's own evaluation on the same runs: what version selection compares with.
  ASSIGN_OR_RETURN(source_eval_, RunEvaluation(config_.sim, EvalRuns()));
  start_ = std::chrono::steady_clock::now();
  last_.temperature = mpo_.initial_temperature;
  return absl::OkStatus();
}

absl::Status Trainer::LearnWhenDue() {
  while (steps_ >= config_.learn_every_steps) {
    steps_ -= config_.learn_every_steps;
    if (table_->size() < config_.min_replay_sequences) continue;
    for (int u = 0; u < config_.updates_per_learn; ++u) {
      ASSIGN_OR_RETURN(std::vector<replay::Sequence> sample, table_->TrySample(seq_per_batch_));
      SequenceBatch batch;
      batch.num_sequences = static_cast<int>(sample.size());
      batch.length = config_.sequence_length;
      batch.data.reserve(size_t(batch.num_sequences) * batch.length * layout_.width());
      for (const auto& s : sample)
        batch.data.insert(batch.data.end(), s.data.begin(), s.data.end());
      // The update, the residual gate and publishing every publish_every_updates.
      ASSIGN_OR_RETURN(last_, core_->Update(batch));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<Trainer::DriveStats> Trainer::Drive(int cycle) {
  const int nv = config_.train_vehicles;
  // Trucks drawn from the fleet's variation (sim.fleet) afresh each cycle, their routes
  // taking the fleet's grade profiles in turn; the paper's setting: the nominal truck.
  std::vector<VehicleSpec> specs = MakeFleetSpecs(
      config_.sim, nv, 1, config_.seed * 100003 + uint64_t(cycle) * 1009, config_.train_noise);
  const int roads = FleetRoadCount(config_.sim);
  for (int i = 0; i < nv; ++i) {
    specs[i].road = (i + cycle) % roads;
    if (nv == 1) specs[i].seed = config_.seed * 100003 + cycle;  // one truck's seed as before
  }
  Fleet fleet(world_, specs, false);
  // One sequence adder per truck: sequences never mix two trucks' steps.
  std::vector<replay::SequenceAdder> adders(
      nv, replay::SequenceAdder(config_.sequence_length, layout_.width()));
  std::vector<float> step(layout_.width());
  Eigen::MatrixXf obs(layout_.obs_size, nv);
  std::vector<policy::VehicleObservation> vobs(nv);
  std::vector<double> src_torque(nv), torque(nv);
  std::vector<int> src_gear(nv), gear(nv);
  std::vector<uint8_t> was_finished(nv);
  StepOutputs out;
  DriveStats stats;
  replay::Sequence seq;
  // The acting rule of every loop (policy/acting.h); the gate's flag is read each step.
  policy::ActingRule rule{kind_, mpo_.policy.gear_head, controller_, gate_->open()};
  // Each truck's decision interval: replay gets one transition per decision, written when
  // its interval ends (with decision_steps 1, after every step as it is taken).
  std::vector<policy::HeldAction> held(nv);
  auto write_decision = [&](int i) -> absl::Status {
    const policy::HeldAction& h = held[i];
    replay::EncodeStep(layout_, obs.col(i).data(), h.decision().action.torque,
                       h.decision().action.gear, h.reward(), h.discount(), h.decision().log_prob,
                       step.data());
    held[i].Take();
    if (adders[i].Add(step.data(), &seq)) RETURN_IF_ERROR(table_->TryInsert(seq));
    return absl::OkStatus();
  };
  while (!fleet.all_finished()) {
    fleet.SourceActions(src_torque.data(), src_gear.data());
    bool any_due = false;
    for (int i = 0; i < nv; ++i) {
      if (fleet.finished(i)) continue;
      vobs[i] = policy::ObserveVehicle(fleet, i, src_torque[i], src_gear[i]);
      if (!held[i].due()) continue;
      // Column i holds the state of truck i's current decision until the next one.
      policy::BuildObservation(kind_, mode_, controller_, vobs[i], obs.col(i).data());
      any_due = true;
    }
    rule.residual_active = gate_->open();
    std::optional<policy::HybridDistribution> d;
    if (any_due) d = learner_->Policy(obs);
    for (int i = 0; i < nv; ++i) {
      if (fleet.finished(i)) {
        torque[i] = 0.0;
        gear[i] = 0;
        continue;
      }
      if (held[i].due()) {
        held[i].Start(policy::Act(rule, *d, i, vobs[i], /*explore=*/true, rng_), vobs[i],
                      controller_.decision_steps);
      }
      const policy::TruckCommand cmd = held[i].Command(rule, vobs[i]);
      torque[i] = cmd.torque_nm;
      gear[i] = cmd.gear_change;
    }
    for (int i = 0; i < nv; ++i) was_finished[i] = fleet.finished(i);
    fleet.Step(torque.data(), gear.data(), &out);
    bool any_done = false;
    for (int i = 0; i < nv; ++i) {
      if (was_finished[i]) continue;
      ++steps_;
      stats.reward_sum += out.reward[i];
      ++stats.steps;
      // A collision is terminal (no value after it); the end of the cycle is a cut-off.
      held[i].Record(out.reward[i], out.terminal[i] ? 0.0 : mpo_.discount);
      if (out.done[i]) held[i].Cut();
      if (held[i].due()) RETURN_IF_ERROR(write_decision(i));
      any_done = any_done || out.done[i];
    }
    if (any_done) {
      // The last state of each run that ended, for bootstrapping; its action fields unused.
      fleet.SourceActions(src_torque.data(), src_gear.data());
      for (int i = 0; i < nv; ++i) {
        if (was_finished[i] || !out.done[i]) continue;
        vobs[i] = policy::ObserveVehicle(fleet, i, src_torque[i], src_gear[i]);
        policy::BuildObservation(kind_, mode_, controller_, vobs[i], obs.col(i).data());
        replay::EncodeFinalStep(layout_, obs.col(i).data(), mpo_.discount, step.data());
        if (adders[i].Add(step.data(), &seq)) RETURN_IF_ERROR(table_->TryInsert(seq));
      }
      for (auto& [i, m] : fleet.TakeFinished()) {
        stats.mpg_sum += m.mpg;
        ++stats.runs;
      }
    }
    RETURN_IF_ERROR(LearnWhenDue());
  }
  return stats;
}

absl::StatusOr<CurveRow> Trainer::EndCycle(int cycle, const DriveStats& drives, bool* stopping) {
  AgentPolicy agent = core_->CurrentAgent();
  ASSIGN_OR_RETURN(EvalResult eval, EvaluateAgent(config_.sim, agent, EvalRuns()));
  // Publishes the current actor with the residual gate's flag (publishing off: nothing).
  RETURN_IF_ERROR(core_->Publish().status());
  CurveRow row;
  row.cycle = cycle;
  row.updates = learner_->num_updates();
  row.eval_mpg = eval.mpg_mean;
  row.eval_accel_rmse = eval.accel_rmse;
  row.eval_shifts = eval.shifts_mean;
  row.eval_mean_reward = eval.mean_reward;
  row.residual_active = agent.residual_active;
  row.train_mpg = drives.runs > 0 ? drives.mpg_sum / drives.runs : 0.0;
  row.critic_loss = last_.critic_loss;
  row.gate_statistic = gate_->critic_loss_ema();
  row.temperature = last_.temperature;
  row.alpha_mean = last_.alpha_mean;
  row.alpha_std = last_.alpha_std;
  row.alpha_gear = last_.alpha_gear;
  row.kl_mean = last_.kl_mean;
  row.kl_std = last_.kl_std;
  row.kl_gear = last_.kl_gear;
  row.gear_entropy = last_.gear_entropy;
  row.eval_gear_off_source = eval.gear_off_source_share;
  row.eval_corridor_s = eval.corridor_violation_s;
  row.eval_collisions = eval.collisions;
  row.train_mean_reward = drives.steps > 0 ? drives.reward_sum / drives.steps : 0.0;
  row.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  {
    std::ofstream out(curve_path_, std::ios::app);
    out << Row(row) << "\n";
    if (!out) return absl::InternalError(absl::StrCat(curve_path_, ": cannot append"));
  }
  RETURN_IF_ERROR(policy::SaveWeights(out_dir_ + "/policy.rplw",
                                      PolicyToWeights(agent, learner_->num_updates())));
  // Version selection, as an operator gates a rollout: the best MPG among versions that keep
  // the accel RMSE budget, cause no collision, shift at most select_max_shift_ratio times as
  // often as the source and spend no more time outside the headway corridor than it does.
  const bool eligible =
      eval.accel_rmse <= config_.select_max_accel_rmse && eval.collisions == 0 &&
      eval.shifts_mean <= config_.select_max_shift_ratio * source_eval_.shifts_mean &&
      eval.corridor_violation_s <= source_eval_.corridor_violation_s + 1e-9;
  if (eligible && (state_.best_cycle == 0 || eval.mpg_mean > state_.best_mpg)) {
    state_.best_cycle = cycle;
    state_.best_mpg = eval.mpg_mean;
    RETURN_IF_ERROR(policy::SaveWeights(out_dir_ + "/best_policy.rplw",
                                        PolicyToWeights(agent, learner_->num_updates())));
  }
  state_.next_cycle = cycle + 1;
  state_.rng_state = rng_.state();
  state_.residual_active = gate_->open();
  state_.critic_loss_ema = gate_->critic_loss_ema();
  *stopping = hooks_.stop != nullptr && hooks_.stop->load();
  if (cycle % config_.checkpoint_every == 0 || cycle == config_.cycles || *stopping) {
    // The four files as one set: written into checkpoint.next, then swapped in.
    RETURN_IF_ERROR(ReplaceDirectoryAtomically(ckpt_, [&](const std::string& dir) -> absl::Status {
      RETURN_IF_ERROR(learner_->Save(dir));
      RETURN_IF_ERROR(table_->Save(dir + "/replay.rplr"));
      return SaveTrainerState(dir + "/trainer_state.txt", state_);
    }));
  }
  return row;
}

absl::Status Trainer::Train(const std::function<void(const CurveRow&)>& progress) {
  for (int cycle = state_.next_cycle; cycle <= config_.cycles; ++cycle) {
    ASSIGN_OR_RETURN(const DriveStats drives, Drive(cycle));
    bool stopping = false;
    ASSIGN_OR_RETURN(const CurveRow row, EndCycle(cycle, drives, &stopping));
    if (progress) progress(row);
    if (stopping && cycle < config_.cycles) {
      return absl::CancelledError(absl::StrCat("stopped after cycle ", cycle, " of ",
                                               config_.cycles,
                                               " (checkpoint written; --resume "
                                               "continues)"));
    }
  }
  return absl::OkStatus();
}

absl::Status Trainer::WriteTable2() {
  AgentPolicy agent = core_->CurrentAgent();
  std::optional<AgentPolicy> best;
  if (state_.best_cycle > 0) {
    ASSIGN_OR_RETURN(AgentPolicy b, LoadAgentPolicy(out_dir_ + "/best_policy.rplw"));
    best = std::move(b);
  }
  std::vector<std::vector<EvalResult>> rows;
  for (const std::string& c : config_.final_eval_cycles) {
    EvalOptions eo;
    eo.cycle = c;
    eo.runs = config_.final_eval_runs;
    eo.noise = true;
    eo.seed = 1;
    std::vector<EvalResult> group;
    ASSIGN_OR_RETURN(EvalResult base, RunEvaluation(config_.sim, eo));
    group.push_back(std::move(base));
    ASSIGN_OR_RETURN(EvalResult mine, EvaluateAgent(config_.sim, agent, eo));
    mine.policy = absl::StrCat(mine.policy, " (final, cycle ", config_.cycles, ")");
    group.push_back(std::move(mine));
    if (best) {
      ASSIGN_OR_RETURN(EvalResult sel, EvaluateAgent(config_.sim, *best, eo));
      sel.policy = absl::StrCat(sel.policy, " (selected, cycle ", state_.best_cycle, ")");
      group.push_back(std::move(sel));
    }
    rows.push_back(std::move(group));
  }
  std::ofstream md(out_dir_ + "/table2.md", std::ios::trunc);
  md << Table2Markdown(rows);
  std::ofstream js(out_dir_ + "/table2.json", std::ios::trunc);
  js << "[";
  bool first = true;
  for (const auto& group : rows) {
    for (const auto& r : group) {
      js << (first ? "" : ",") << RowJson(r);
      first = false;
    }
  }
  js << "]\n";
  if (!md || !js) return absl::InternalError(absl::StrCat(out_dir_, ": cannot write table2"));
  return absl::OkStatus();
}

}  // namespace

absl::Status RunTraining(const TrainConfig& config, const std::string& out_dir, bool resume,
                         const std::function<void(const CurveRow&)>& progress,
                         const TrainHooks& hooks) {
  RETURN_IF_ERROR(config.Validate());
  Trainer trainer(config, out_dir, hooks);
  RETURN_IF_ERROR(trainer.SetUp(resume));
  RETURN_IF_ERROR(trainer.Train(progress));
  return trainer.WriteTable2();
}

}  // namespace rpl::learner
