#include "policy/agent_policy.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

using ::testing::HasSubstr;

AgentPolicy Policy(AgentKind kind, int inputs) {
  AgentPolicy p;
  p.kind = kind;
  p.actor = *Mlp::Create({inputs, 8, kHeadSize}, {.seed = 1});
  return p;
}

TEST(AgentPolicyTest, TheInputSizeSaysTheObservationMode) {
  for (AgentKind kind : {AgentKind::kRl, AgentKind::kRpl}) {
    for (ObservationMode mode : {ObservationMode::kPaper, ObservationMode::kEcoAssist}) {
      auto back = PolicyFromWeights(PolicyToWeights(Policy(kind, ObservationSize(kind, mode)), 3));
      ASSERT_TRUE(back.ok()) << back.status();
      EXPECT_EQ(back->kind, kind);
      EXPECT_EQ(back->observation(), mode) << ObservationModeName(mode);
      EXPECT_TRUE(CheckPolicyObservation(*back, mode).ok());
    }
  }
}

TEST(AgentPolicyTest, PolicyFilesRecordNoModeSoOldOnesStayPaperPolicies) {
  const WeightSet w = PolicyToWeights(Policy(AgentKind::kRpl, 6), 1);
  for (const auto& [key, value] : w.metadata) EXPECT_EQ(key.find("observation"), std::string::npos);
  EXPECT_EQ(PolicyFromWeights(w)->observation(), ObservationMode::kPaper);
}

TEST(AgentPolicyTest, AnInputSizeOfNeitherStateIsRefusedNamingTheSizes) {
  auto p = PolicyFromWeights(PolicyToWeights(Policy(AgentKind::kRpl, 7), 1));
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(p.status().message(), HasSubstr("does not fit a rpl policy"));
  EXPECT_THAT(p.status().message(), HasSubstr("6 inputs: paper state, or 9: eco_assist"));
  auto rl = PolicyFromWeights(PolicyToWeights(Policy(AgentKind::kRl, 9), 1));
  ASSERT_FALSE(rl.ok());
  EXPECT_THAT(rl.status().message(), HasSubstr("4 inputs: paper state, or 7: eco_assist"));
}

TEST(AgentPolicyTest, AModeMismatchNamesBothStates) {
  const AgentPolicy paper = Policy(AgentKind::kRpl, 6);
  absl::Status s = CheckPolicyObservation(paper, ObservationMode::kEcoAssist);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(),
            "the policy reads the paper state (6 inputs), the sim config's observation is "
            "eco_assist (9 inputs)");
  s = CheckPolicyObservation(Policy(AgentKind::kRl, 7), ObservationMode::kPaper);
  EXPECT_EQ(s.message(),
            "the policy reads the eco_assist state (7 inputs), the sim config's observation is "
            "paper (4 inputs)");
}

TEST(AgentPolicyTest, TheDecisionIntervalTravelsWithThePolicy) {
  AgentPolicy p = Policy(AgentKind::kRpl, 9);
  p.controller.decision_steps = 5;
  WeightSet w = PolicyToWeights(p, 2);
  EXPECT_EQ(w.metadata.at("decision_steps"), "5");
  auto back = PolicyFromWeights(w);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->controller.decision_steps, 5);
  // Files written before the decision interval decide every plant step.
  w.metadata.erase("decision_steps");
  EXPECT_EQ(PolicyFromWeights(w)->controller.decision_steps, 1);
  for (const char* bad : {"0", "2.5", "51", "nan", "1e300"}) {
    w.metadata["decision_steps"] = bad;
    auto refused = PolicyFromWeights(w);
    ASSERT_FALSE(refused.ok()) << bad;
    EXPECT_THAT(refused.status().message(), HasSubstr("decision_steps")) << bad;
  }
}

}  // namespace
}  // namespace rpl::policy
