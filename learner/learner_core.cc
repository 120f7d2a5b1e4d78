#include "learner/learner_core.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace rpl::learner {

const char* GateTestName(GateTest t) { return t == GateTest::kRelative ? "relative" : "absolute"; }

absl::StatusOr<GateTest> ParseGateTest(const std::string& name) {
  if (name == "relative") return GateTest::kRelative;
  if (name == "absolute") return GateTest::kAbsolute;
  return absl::InvalidArgumentError(
      absl::StrCat("gate_test '", name, "' must be 'relative' or 'absolute'"));
}

absl::Status GateOptions::Validate() const {
  if (!(critic_loss_threshold > 0) || !std::isfinite(critic_loss_threshold)) {
    return absl::InvalidArgumentError(
        absl::StrCat("critic_loss_threshold (", critic_loss_threshold, ") must be > 0"));
  }
  if (!(critic_loss_ema_rate > 0 && critic_loss_ema_rate <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrCat("critic_loss_ema_rate (", critic_loss_ema_rate, ") must be in (0, 1]"));
  }
  if (min_updates < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("gate_min_updates (", min_updates, ") must be >= 0"));
  }
  return absl::OkStatus();
}

bool ResidualGate::Observe(double critic_loss, double target_variance, int64_t updates) {
  double x = critic_loss;
  if (options_.test == GateTest::kRelative) {
    // A batch of equal targets has nothing to explain: count it as unexplained.
    x = target_variance > 0 ? critic_loss / (0.5 * target_variance) : 1.0;
  }
  if (!std::isfinite(x)) return false;
  const double rate = options_.critic_loss_ema_rate;
  ema_ = ema_ < 0 ? x : (1 - rate) * ema_ + rate * x;
  if (kind_ == policy::AgentKind::kRpl && !open_ && updates >= options_.min_updates &&
      ema_ < options_.critic_loss_threshold) {
    open_ = true;
    return true;
  }
  return false;
}

absl::StatusOr<std::unique_ptr<LearnerCore>> LearnerCore::Create(
    const LearnerCoreOptions& options) {
  RETURN_IF_ERROR(options.gate.Validate());
  ASSIGN_OR_RETURN(std::unique_ptr<MpoLearner> learner,
                   MpoLearner::Create(policy::ObservationSize(options.agent, options.observation),
                                      options.mpo, options.agent == policy::AgentKind::kRpl));
  return std::unique_ptr<LearnerCore>(new LearnerCore(options, std::move(learner)));
}

absl::StatusOr<UpdateStats> LearnerCore::Update(const SequenceBatch& batch,
                                                std::shared_ptr<const PublishedPolicy>* published) {
  if (published != nullptr) published->reset();
  ASSIGN_OR_RETURN(UpdateStats st, learner_->Update(batch, gate_.policy_applied()));
  gate_.Observe(st.critic_loss, st.target_variance, learner_->num_updates());
  if (options_.store != nullptr && options_.publish_every_updates > 0 &&
      learner_->num_updates() % options_.publish_every_updates == 0) {
    ASSIGN_OR_RETURN(std::shared_ptr<const PublishedPolicy> p, Publish());
    if (published != nullptr) *published = std::move(p);
  }
  return st;
}

AgentPolicy LearnerCore::CurrentAgent() const {
  return AgentPolicy{options_.agent, learner_->actor(), options_.controller, options_.mpo.policy,
                     gate_.policy_applied()};
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> LearnerCore::Publish() {
  if (options_.store == nullptr) return std::shared_ptr<const PublishedPolicy>();
  return options_.store->Publish(CurrentAgent());
}

}  // namespace rpl::learner
