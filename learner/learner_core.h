// What every learner loop shares, in process (`rpl train`) or as a service (`rpl-learner`):
// the MPO learner, the RPL residual gate and publishing to a PolicyStore.
//
// ResidualGate: the RPL agent applies (and trains) its residual only once the critic has
// learnt the source's values. An exponential moving average of a critic statistic is kept and
// the gate opens for good the first time, after at least min_updates updates, that the average
// falls below critic_loss_threshold (beta):
//   relative (the default)  the statistic is critic loss / (0.5 variance of the Retrace targets):
//                           the share of the targets' variance the critic leaves unexplained.
//                           Scale-free: returns scale as 1 / (1 - gamma), an absolute loss
//                           threshold does not (a random network's 15-step returns passed
//                           beta = 0.1 in the first update).
//   absolute (the paper's)  the statistic is the critic loss itself.
// min_updates (e.g. a few target periods) keeps the test from passing before the target
// critic has been refreshed with what the online one learnt. The RL agent's policy is always
// applied.
//
// LearnerCore::Update() is one step of the loop: an MPO update on a batch (the policy trained
// only when the gate is open), the gate folded with its critic loss, and every
// publish_every_updates updates the current actor published as the next version.
//
// Not thread-safe: one thread drives a LearnerCore (as MpoLearner).
#ifndef RPL_LEARNER_LEARNER_CORE_H_
#define RPL_LEARNER_LEARNER_CORE_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "learner/agent_eval.h"
#include "learner/mpo_learner.h"
#include "learner/policy_store.h"
#include "policy/controller.h"

namespace rpl::learner {

enum class GateTest { kRelative, kAbsolute };
const char* GateTestName(GateTest t);  // "relative", "absolute"
absl::StatusOr<GateTest> ParseGateTest(const std::string& name);

struct GateOptions {
  double critic_loss_threshold = 0.1;  // beta
  double critic_loss_ema_rate = 0.05;  // weight of the newest update in the average
  int64_t min_updates = 500;           // five target periods of 100
  GateTest test = GateTest::kRelative;
  absl::Status Validate() const;  // names the field (gate_*, critic_loss_*) that is wrong
};

class ResidualGate {
 public:
  ResidualGate(policy::AgentKind kind, const GateOptions& options)
      : kind_(kind), options_(options) {}

  // Folds one update's statistic into the average (the first update sets it) and opens the
  // gate (RPL) when the test passes. `updates`: the learner's update count after it. True when
  // the gate opened now.
  bool Observe(double critic_loss, double target_variance, int64_t updates);

  // The gate's own state: RPL has opened it (always false for RL).
  bool open() const { return open_; }
  // Whether the policy is applied and trained: the RL agent always, RPL once the gate is open.
  // The residual_active flag of the published AgentPolicy.
  bool policy_applied() const { return kind_ == policy::AgentKind::kRl || open_; }
  // The moving average of the tested statistic; < 0 before the first update.
  double critic_loss_ema() const { return ema_; }
  const GateOptions& options() const { return options_; }

  // State from a checkpoint.
  void Restore(bool open, double critic_loss_ema) {
    open_ = open;
    ema_ = critic_loss_ema;
  }

 private:
  policy::AgentKind kind_;
  GateOptions options_;
  bool open_ = false;
  double ema_ = -1.0;
};

struct LearnerCoreOptions {
  policy::AgentKind agent = policy::AgentKind::kRpl;
  // The state the networks read (SimConfig::observation): their input size,
  // ObservationSize(agent, observation), and so the replay rows' width.
  policy::ObservationMode observation = policy::ObservationMode::kEcoAssist;
  // The controller the published policies carry (num_gears of the truck set).
  policy::ControllerConfig controller;
  // The learner's config; its seed is used as it is.
  MpoConfig mpo;
  GateOptions gate;
  // Where versions go; null: no publishing. Must outlive the core.
  PolicyStore* store = nullptr;
  // Update() publishes when the update count is a multiple of this; 0: only Publish() does.
  int publish_every_updates = 0;
};

class LearnerCore {
 public:
  // InvalidArgument for a bad MPO config.
  static absl::StatusOr<std::unique_ptr<LearnerCore>> Create(const LearnerCoreOptions& options);

  // One update (see above). `published`, when given, is set to the version published by this
  // update, or to null when none was.
  absl::StatusOr<UpdateStats> Update(const SequenceBatch& batch,
                                     std::shared_ptr<const PublishedPolicy>* published = nullptr);

  // The policy vehicles would run now: the online actor with the gate's residual flag.
  AgentPolicy CurrentAgent() const;
  // Publishes CurrentAgent() as the next version; null (and OK) without a store.
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> Publish();

  MpoLearner& learner() { return *learner_; }
  const MpoLearner& learner() const { return *learner_; }
  ResidualGate& gate() { return gate_; }
  const ResidualGate& gate() const { return gate_; }
  const LearnerCoreOptions& options() const { return options_; }

 private:
  LearnerCore(const LearnerCoreOptions& options, std::unique_ptr<MpoLearner> learner)
      : options_(options), learner_(std::move(learner)), gate_(options.agent, options.gate) {}

  LearnerCoreOptions options_;
  std::unique_ptr<MpoLearner> learner_;
  ResidualGate gate_;
};

}  // namespace rpl::learner

#endif  // RPL_LEARNER_LEARNER_CORE_H_
