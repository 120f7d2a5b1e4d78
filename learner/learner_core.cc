#include "learner/learner_core.h"

#include "common/status_macros.h"

namespace rpl::learner {

bool ResidualGate::Observe(double critic_loss) {
  ema_ = ema_ < 0 ? critic_loss : (1 - rate_) * ema_ + rate_ * critic_loss;
  if (kind_ == policy::AgentKind::kRpl && !open_ && ema_ < threshold_) {
    open_ = true;
    return true;
  }
  return false;
}

absl::StatusOr<std::unique_ptr<LearnerCore>> LearnerCore::Create(
    const LearnerCoreOptions& options) {
  ASSIGN_OR_RETURN(std::unique_ptr<MpoLearner> learner,
                   MpoLearner::Create(policy::ObservationSize(options.agent, options.observation),
                                      options.mpo, options.agent == policy::AgentKind::kRpl));
  return std::unique_ptr<LearnerCore>(new LearnerCore(options, std::move(learner)));
}

absl::StatusOr<UpdateStats> LearnerCore::Update(const SequenceBatch& batch,
                                                std::shared_ptr<const PublishedPolicy>* published) {
  if (published != nullptr) published->reset();
  ASSIGN_OR_RETURN(UpdateStats st, learner_->Update(batch, gate_.policy_applied()));
  gate_.Observe(st.critic_loss);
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
