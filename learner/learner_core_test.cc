#include "learner/learner_core.h"

#include "gtest/gtest.h"

namespace rpl::learner {
namespace {

GateOptions Absolute(double threshold, double rate, int64_t min_updates = 0) {
  GateOptions g;
  g.critic_loss_threshold = threshold;
  g.critic_loss_ema_rate = rate;
  g.min_updates = min_updates;
  g.test = GateTest::kAbsolute;
  return g;
}

TEST(ResidualGateTest, AbsoluteOpensOnceTheCriticLossAverageFallsBelowTheThreshold) {
  ResidualGate gate(policy::AgentKind::kRpl, Absolute(0.1, 0.5));
  EXPECT_FALSE(gate.policy_applied());
  EXPECT_LT(gate.critic_loss_ema(), 0);
  EXPECT_FALSE(gate.Observe(0.3, 1.0, 1));  // the first update sets the average
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.3);
  EXPECT_FALSE(gate.Observe(0.0, 1.0, 2));  // 0.15
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.15);
  EXPECT_TRUE(gate.Observe(0.0, 1.0, 3));  // 0.075 < 0.1: opens now
  EXPECT_TRUE(gate.open());
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_FALSE(gate.Observe(10.0, 1.0, 4));  // and stays open
  EXPECT_TRUE(gate.policy_applied());
}

TEST(ResidualGateTest, NotBeforeMinUpdatesWhateverTheLoss) {
  ResidualGate gate(policy::AgentKind::kRpl, Absolute(0.1, 1.0, 500));
  for (int u = 1; u < 500; ++u) ASSERT_FALSE(gate.Observe(0.0, 1.0, u)) << u;
  EXPECT_FALSE(gate.open());
  EXPECT_TRUE(gate.Observe(0.0, 1.0, 500));
}

TEST(ResidualGateTest, RelativeTestIsScaleFree) {
  // The same critic at two return scales (returns scale as 1 / (1 - gamma)): the absolute
  // test passes on the small scale only; the relative test gives the same answer on both.
  for (double scale : {1.0, 100.0}) {
    GateOptions g;
    g.critic_loss_threshold = 0.1;
    g.critic_loss_ema_rate = 1.0;
    g.min_updates = 0;
    ResidualGate relative(policy::AgentKind::kRpl, g);
    // Loss 0.3 of the targets' half variance (0.5 * 0.2 = 0.1): not yet learnt.
    EXPECT_FALSE(relative.Observe(0.03 * scale * scale, 0.2 * scale * scale, 1)) << scale;
    EXPECT_NEAR(relative.critic_loss_ema(), 0.3, 1e-12);
    // 5 % of it unexplained: learnt.
    EXPECT_TRUE(relative.Observe(0.005 * scale * scale, 0.2 * scale * scale, 2)) << scale;
    ResidualGate absolute(policy::AgentKind::kRpl, Absolute(0.1, 1.0));
    EXPECT_EQ(absolute.Observe(0.03 * scale * scale, 0.2 * scale * scale, 1), scale == 1.0);
  }
  // Targets without variance have nothing to explain: never "learnt".
  GateOptions g;
  g.min_updates = 0;
  ResidualGate gate(policy::AgentKind::kRpl, g);
  EXPECT_FALSE(gate.Observe(0.0, 0.0, 1));
}

TEST(ResidualGateTest, RlPolicyIsAlwaysApplied) {
  ResidualGate gate(policy::AgentKind::kRl, Absolute(0.1, 0.05));
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_FALSE(gate.Observe(0.0, 1.0, 1000));
  EXPECT_FALSE(gate.open());
}

TEST(ResidualGateTest, RestoreSetsTheState) {
  ResidualGate gate(policy::AgentKind::kRpl, GateOptions{});
  gate.Restore(true, 0.02);
  EXPECT_TRUE(gate.policy_applied());
  EXPECT_DOUBLE_EQ(gate.critic_loss_ema(), 0.02);
}

TEST(GateOptionsTest, BadValuesAreNamed) {
  GateOptions g;
  g.min_updates = -1;
  EXPECT_NE(g.Validate().message().find("gate_min_updates"), std::string::npos);
  g = GateOptions{};
  g.critic_loss_ema_rate = 0;
  EXPECT_NE(g.Validate().message().find("critic_loss_ema_rate"), std::string::npos);
  EXPECT_FALSE(ParseGateTest("sometimes").ok());
  EXPECT_EQ(*ParseGateTest("absolute"), GateTest::kAbsolute);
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
