// `rpl train`: the paper's protocol in one process. One truck drives training cycles on the
// noisy training route (FTP-75+HUDDS by default), exploring with the stochastic policy; every
// learn_every_steps steps the learner makes updates_per_learn MPO updates from the replay
// table; after each training cycle the policy's mode is evaluated on the noise-free route.
// For the RPL agent the residual is applied only once the residual gate opens (learner_core.h).
//
// Writes into the output directory:
//   curve.csv            one row per training cycle (see kCurveHeader)
//   checkpoint/          networks, optimiser state, duals, counters, replay, trainer state
//   policy.rplw          the latest actor with its metadata (what vehicles download)
//   table2.md, table2.json   final Table 2 rows of the baseline and the agent
//   policy_versions/     with publish_every_updates > 0: the published versions (a PolicyStore
//                        directory, policy_vNNNNNNNN.rplw), numbered on across --resume
#ifndef RPL_LEARNER_TRAIN_H_
#define RPL_LEARNER_TRAIN_H_

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/yaml_config.h"
#include "fleet_sim/config.h"
#include "learner/learner_core.h"
#include "learner/mpo_learner.h"
#include "learner/policy_store.h"
#include "policy/controller.h"

namespace rpl::learner {

struct TrainConfig {
  policy::AgentKind agent = policy::AgentKind::kRpl;
  fleet_sim::SimConfig sim;
  policy::ControllerConfig controller;
  MpoConfig mpo;
  std::string train_cycle = "ftp75+hudds";
  std::string eval_cycle = "ftp75+hudds";
  bool train_noise = true;
  int cycles = 100;              // training cycles
  int learn_every_steps = 250;   // paper: learn every 250 simulation steps
  int updates_per_learn = 1;     // gradient updates per learning phase
  int batch_transitions = 3072;  // Table 1; drawn as sequences of sequence_length - 1
  int sequence_length = 16;      // steps per replayed sequence: 15 transitions (Table 1)
  int64_t replay_max_sequences = 200000;
  int64_t min_replay_sequences = 100;
  // The residual gate (learner/learner_core.h): YAML keys critic_loss_threshold (beta),
  // critic_loss_ema_rate, gate_min_updates, gate_test (relative | absolute).
  GateOptions gate;
  // Trucks driving the training route at once, each with its own noise seed, one batched
  // policy pass for all: the paper's protocol per truck (an update every learn_every_steps of
  // each truck's steps), n times the experience per cycle. 1: the paper's single truck.
  int train_vehicles = 1;
  // Noise-free runs of the evaluation after each cycle (trucks of MakeFleetSpecs with seed 1:
  // with the default fleet, run i drives grade profile i % 3). Their mean is the curve's row.
  int eval_runs = 3;
  int checkpoint_every = 5;  // cycles
  // Version selection, as a fleet operator would gate a rollout: the policy of the cycle with
  // the best evaluated MPG whose accel RMSE is at most this ...
  // ... and no collision, at most select_max_shift_ratio times the source's shifts and no more
  // time outside the headway corridor than the source on the same evaluation runs.
  double select_max_accel_rmse = 0.45;
  double select_max_shift_ratio = 1.3;
  // Final Table 2: runs per cycle (noisy) and the cycles.
  int final_eval_runs = 25;
  std::vector<std::string> final_eval_cycles = {"ftp75+hudds", "artemis_urban", "wltc3b_hd"};
  // Publishing, as the learner serves weights to the fleet: every this many updates, and after
  // each cycle's evaluation, the current actor (the AgentPolicy that is evaluated, with its
  // residual flag) is published as the next version to a PolicyStore over
  // out_dir/policy_versions/. 0 (the default): no publishing.
  int publish_every_updates = 0;
  uint64_t seed = 1;
  absl::Status Validate() const;
};

// Reads a YAML file: top-level keys of TrainConfig, with sections sim (a SimConfig), controller
// and mpo. Unknown keys are rejected; errors name the file, line and field.
absl::StatusOr<TrainConfig> LoadTrainConfig(const std::string& path);

// The `controller` and `mpo` sections of a config file, as rpl train, rpl-learner and rpl-actor
// read them (keys as in deploy/config/train_rpl.yaml; unread keys are reported by the
// document's Finish()).
void ReadControllerConfig(YamlSection controller, policy::ControllerConfig* c);
void ReadMpoConfig(YamlSection mpo, MpoConfig* c);
// The gate's keys of a config's top level (see TrainConfig::gate); an unknown gate_test is
// InvalidArgument naming it.
absl::Status ReadGateOptions(YamlSection root, GateOptions* g);

// One row of curve.csv.
struct CurveRow {
  int cycle = 0;
  int64_t updates = 0;
  double eval_mpg = 0, eval_accel_rmse = 0, eval_shifts = 0, eval_mean_reward = 0;
  bool residual_active = false;
  double train_mpg = 0, critic_loss = 0, temperature = 0, wall_s = 0;
  // The gate's moving average (learner_core.h), the last update's multipliers, KLs and gear
  // entropy, and the evaluation's share of steps off the source's gear, corridor time (s) and
  // collisions.
  double gate_statistic = 0, alpha_mean = 0, alpha_std = 0, alpha_gear = 0;
  double kl_mean = 0, kl_std = 0, kl_gear = 0, gear_entropy = 0;
  double eval_gear_off_source = 0, eval_corridor_s = 0;
  int eval_collisions = 0;
  // The training drives' mean reward per plant step (noisy lead, sampled actions), beside the
  // evaluation's (noise-free lead, the policy's mode).
  double train_mean_reward = 0;
};
extern const char kCurveHeader[];

// Runs (or, with `resume` and a checkpoint in out_dir, continues) training. Writes
// out_dir/curve.csv, policy.rplw (the latest policy), best_policy.rplw (the selected one),
// checkpoint/, table2.md and table2.json. `progress` is
// called after every cycle. Errors: a bad config, an unwritable out_dir, a corrupt or
// mismatched checkpoint (named), and any simulator error.
absl::Status RunTraining(const TrainConfig& config, const std::string& out_dir, bool resume,
                         const std::function<void(const CurveRow&)>& progress);

// What a caller may hand the training loop besides the config.
struct TrainHooks {
  // Where versions are published when config.publish_every_updates > 0. Null: the loop opens
  // its own store over out_dir/policy_versions/. A given store should persist to that
  // directory too, so that numbering continues across resume; it must outlive the call.
  PolicyStore* store = nullptr;
  // Checked after every cycle: when set, the loop writes a checkpoint of that cycle and returns
  // Cancelled (naming the cycle) without the final Table 2; `--resume` continues from there.
  const std::atomic<bool>* stop = nullptr;
  // Log lines (a leftover of an interrupted checkpoint removed); null: stderr, "rpl train: ".
  std::function<void(const std::string& line)> log;
};
absl::Status RunTraining(const TrainConfig& config, const std::string& out_dir, bool resume,
                         const std::function<void(const CurveRow&)>& progress,
                         const TrainHooks& hooks);

// The directory of published versions inside a training output directory.
std::string PolicyVersionsDir(const std::string& out_dir);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_TRAIN_H_
