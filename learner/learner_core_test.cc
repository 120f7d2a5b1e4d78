#include "learner/learner_core.h"

#include "gtest/gtest.h"

namespace rpl::learner {
namespace {

TEST(ResidualGateTest, OpensOnceTheCriticLossAverageFallsBelowTheThreshold) {
  ResidualGate gate(policy::AgentKind::kRpl, 0.1, 0.5);
  EXPECT_FALSE(gate.policy_applied());
  EXPECT_LT(gate.critic_loss_ema(), 0);
  EXPECT_FALSE(gate.Observe(0.3));  // the first update sets the average
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.3);
  EXPECT_FALSE(gate.Observe(0.0));  // 0.15
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.15);
  EXPECT_TRUE(gate.Observe(0.0));  // 0.075 < 0.1: opens now
  EXPECT_TRUE(gate.open());
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_FALSE(gate.Observe(10.0));  // and stays open
  EXPECT_TRUE(gate.policy_applied());
}

TEST(ResidualGateTest, RlPolicyIsAlwaysApplied) {
  ResidualGate gate(policy::AgentKind::kRl, 0.1, 0.05);
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_FALSE(gate.Observe(0.0));
  EXPECT_FALSE(gate.open());
}

TEST(ResidualGateTest, RestoreSetsTheState) {
  ResidualGate gate(policy::AgentKind::kRpl, 0.1, 0.05);
  gate.Restore(true, 0.02);
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.02);
}

TEST(LearnerCoreTest, PublishesTheCurrentAgentWithTheGateFlag) {
  auto store = PolicyStore::Open({});
  ASSERT_TRUE(store.ok());
  LearnerCoreOptions o;
  o.mpo.hidden_sizes = {8};
  o.store = store->get();
  o.publish_every_updates = 1;
  auto core = LearnerCore::Create(o);
  ASSERT_TRUE(core.ok()) << core.status();
  auto p = (*core)->Publish();
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ((*p)->version, 1u);
  EXPECT_FALSE((*p)->residual_active);
  (*core)->gate().Restore(true, 0.01);
  p = (*core)->Publish();
  ASSERT_TRUE(p.ok());
  EXPECT_TRUE((*p)->residual_active);
  EXPECT_EQ((*core)->CurrentAgent().actor.layer_sizes(), (*core)->learner().actor().layer_sizes());
}

}  // namespace
}  // namespace rpl::learner
