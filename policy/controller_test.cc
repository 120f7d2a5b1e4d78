#include "policy/controller.h"

#include "gtest/gtest.h"
#include "policy/acting.h"

namespace rpl::policy {
namespace {

VehicleObservation Obs() {
  VehicleObservation v;
  v.speed_mps = 15;
  v.accel_mps2 = 0.5;
  v.desired_accel_mps2 = -1;
  v.gear = 10;
  v.source_torque_nm = 4000;
  v.source_gear_change = 1;
  v.gap_m = 45;
  v.closing_speed_mps = 2.5;
  v.time_headway_s = 3;
  return v;
}

TEST(ControllerTest, ObservationsAreScaledStateAndSourceActions) {
  ControllerConfig c;
  float rl[4], rpl[6];
  BuildObservation(AgentKind::kRl, ObservationMode::kPaper, c, Obs(), rl);
  BuildObservation(AgentKind::kRpl, ObservationMode::kPaper, c, Obs(), rpl);
  EXPECT_FLOAT_EQ(rl[0], 0.5f);
  EXPECT_FLOAT_EQ(rl[1], 0.25f);
  EXPECT_FLOAT_EQ(rl[2], -0.5f);
  EXPECT_FLOAT_EQ(rl[3], 1.0f);  // top gear
  for (int k = 0; k < 4; ++k) EXPECT_EQ(rl[k], rpl[k]);
  EXPECT_FLOAT_EQ(rpl[4], 0.2f);
  EXPECT_FLOAT_EQ(rpl[5], 1.0f);
  EXPECT_EQ(ObservationSize(AgentKind::kRl, ObservationMode::kPaper), 4);
  EXPECT_EQ(ObservationSize(AgentKind::kRpl, ObservationMode::kPaper), 6);
}

// The paper's state, bit for bit as before the eco_assist mode existed (the expressions of
// that version), so that policies trained on it read the same inputs.
TEST(ControllerTest, PaperObservationIsUnchangedValueForValue) {
  ControllerConfig c;
  VehicleObservation v = Obs();
  v.gear = 3;
  v.speed_mps = 17.3;
  v.accel_mps2 = -0.37;
  v.desired_accel_mps2 = 0.11;
  v.source_torque_nm = -1234.5;
  v.source_gear_change = -1;
  v.gap_m = 1e6;  // ignored in paper mode
  float rpl[7];
  rpl[6] = 42.0f;  // not written
  BuildObservation(AgentKind::kRpl, ObservationMode::kPaper, c, v, rpl);
  const double mid = 0.5 * (c.num_gears + 1);
  const float want[6] = {static_cast<float>(v.speed_mps / c.speed_scale_mps),
                         static_cast<float>(v.accel_mps2 / c.accel_scale_mps2),
                         static_cast<float>(v.desired_accel_mps2 / c.accel_scale_mps2),
                         static_cast<float>((v.gear - mid) / (mid - 1.0)),
                         static_cast<float>(v.source_torque_nm / c.source_torque_scale_nm),
                         static_cast<float>(v.source_gear_change)};
  for (int k = 0; k < 6; ++k) EXPECT_EQ(rpl[k], want[k]) << k;
  EXPECT_EQ(rpl[6], 42.0f);
  float rl[5];
  rl[4] = 42.0f;
  BuildObservation(AgentKind::kRl, ObservationMode::kPaper, c, v, rl);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(rl[k], want[k]) << k;
  EXPECT_EQ(rl[4], 42.0f);
}

TEST(ControllerTest, EcoAssistAppendsGapClosingSpeedAndHeadway) {
  ControllerConfig c;
  float paper[6], rpl[9], rl[7];
  BuildObservation(AgentKind::kRpl, ObservationMode::kPaper, c, Obs(), paper);
  BuildObservation(AgentKind::kRpl, ObservationMode::kEcoAssist, c, Obs(), rpl);
  BuildObservation(AgentKind::kRl, ObservationMode::kEcoAssist, c, Obs(), rl);
  for (int k = 0; k < 6; ++k) EXPECT_EQ(rpl[k], paper[k]) << k;
  EXPECT_FLOAT_EQ(rpl[6], 0.45f);  // 45 m / 100 m
  EXPECT_FLOAT_EQ(rpl[7], 0.25f);  // 2.5 m/s / 10 m/s, closing
  EXPECT_FLOAT_EQ(rpl[8], 0.3f);   // 3 s / 10 s
  for (int k = 0; k < 4; ++k) EXPECT_EQ(rl[k], paper[k]) << k;
  for (int k = 0; k < 3; ++k) EXPECT_EQ(rl[4 + k], rpl[6 + k]) << k;
  EXPECT_EQ(ObservationSize(AgentKind::kRl, ObservationMode::kEcoAssist), 7);
  EXPECT_EQ(ObservationSize(AgentKind::kRpl, ObservationMode::kEcoAssist), 9);
}

TEST(ControllerTest, EcoAssistInputsAreClippedToTheirRanges) {
  ControllerConfig c;
  VehicleObservation v = Obs();
  float s[9];
  v.gap_m = 1000;             // lead far away
  v.closing_speed_mps = -45;  // pulling away fast
  v.time_headway_s = 10;      // the cap
  BuildObservation(AgentKind::kRpl, ObservationMode::kEcoAssist, c, v, s);
  EXPECT_FLOAT_EQ(s[6], 3.0f);
  EXPECT_FLOAT_EQ(s[7], -3.0f);
  EXPECT_FLOAT_EQ(s[8], 1.0f);
  v.gap_m = -2;  // overlapping after a collision
  v.closing_speed_mps = 80;
  v.time_headway_s = 0;
  BuildObservation(AgentKind::kRpl, ObservationMode::kEcoAssist, c, v, s);
  EXPECT_FLOAT_EQ(s[6], 0.0f);
  EXPECT_FLOAT_EQ(s[7], 3.0f);
  EXPECT_FLOAT_EQ(s[8], 0.0f);
}

TEST(ControllerTest, ObservationModesParseAndFollowFromTheInputSize) {
  EXPECT_EQ(*ParseObservationMode("paper"), ObservationMode::kPaper);
  EXPECT_EQ(*ParseObservationMode("eco_assist"), ObservationMode::kEcoAssist);
  auto bad = ParseObservationMode("radar");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("'radar'"), std::string::npos) << bad.status();
  EXPECT_STREQ(ObservationModeName(ObservationMode::kEcoAssist), "eco_assist");
  EXPECT_EQ(*ObservationModeForSize(AgentKind::kRl, 4), ObservationMode::kPaper);
  EXPECT_EQ(*ObservationModeForSize(AgentKind::kRl, 7), ObservationMode::kEcoAssist);
  EXPECT_EQ(*ObservationModeForSize(AgentKind::kRpl, 6), ObservationMode::kPaper);
  EXPECT_EQ(*ObservationModeForSize(AgentKind::kRpl, 9), ObservationMode::kEcoAssist);
  auto none = ObservationModeForSize(AgentKind::kRpl, 7);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message(), "7 inputs fit no rpl state (6: paper, 9: eco_assist)");
}

TEST(ControllerTest, RlActionIsAppliedAsItIsWithinItsRange) {
  ControllerConfig c;
  TruckCommand cmd = MixAction(AgentKind::kRl, GearHead::kSummed, c, Obs(), {0.2, 0}, true);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 0.2 * c.rl_torque_scale_nm);
  EXPECT_EQ(cmd.gear_change, -1);
  EXPECT_DOUBLE_EQ(MixAction(AgentKind::kRl, GearHead::kSummed, c, Obs(), {7.0, 1}, true).torque_nm,
                   c.rl_torque_scale_nm);
}

TEST(ControllerTest, ResidualIsAddedToTheSourceOnlyOnceActive) {
  ControllerConfig c;
  TruckCommand off = MixAction(AgentKind::kRpl, GearHead::kSummed, c, Obs(), {0.5, 0}, false);
  EXPECT_DOUBLE_EQ(off.torque_nm, 4000);
  EXPECT_EQ(off.gear_change, 1);
  TruckCommand on = MixAction(AgentKind::kRpl, GearHead::kSummed, c, Obs(), {-0.5, 0}, true);
  EXPECT_DOUBLE_EQ(on.torque_nm, 4000 - 0.5 * c.rpl_torque_scale_nm);
  EXPECT_EQ(on.gear_change, 0);  // +1 source, -1 residual
  EXPECT_EQ(MixAction(AgentKind::kRpl, GearHead::kSummed, c, Obs(), {0, 2}, true).gear_change,
            1);  // limited
}

TEST(ControllerTest, TheTorqueIsTheSourcesForTheGearTheChangeEngages) {
  ControllerConfig c;
  VehicleObservation v = Obs();             // source: +1 at 4000 N*m
  v.source_torque_for_change_nm[0] = 9000;  // down a gear
  v.source_torque_for_change_nm[1] = 6000;  // stay
  v.source_torque_for_change_nm[2] = 4000;  // up a gear (the source's)
  // Summed: residual -1 on the source's +1 keeps the gear, with the torque for that gear.
  TruckCommand keep = MixAction(AgentKind::kRpl, GearHead::kSummed, c, v, {0.0, 0}, true);
  EXPECT_EQ(keep.gear_change, 0);
  EXPECT_DOUBLE_EQ(keep.torque_nm, 6000);
  // Prior: the index is the applied change itself.
  TruckCommand down = MixAction(AgentKind::kRpl, GearHead::kPrior, c, v, {0.1, 0}, true);
  EXPECT_EQ(down.gear_change, -1);
  EXPECT_DOUBLE_EQ(down.torque_nm, 9000 + 0.1 * c.rpl_torque_scale_nm);
  TruckCommand src = MixAction(AgentKind::kRpl, GearHead::kPrior, c, v, {0.0, 2}, true);
  EXPECT_EQ(src.gear_change, 1);
  EXPECT_DOUBLE_EQ(src.torque_nm, 4000);
  // Not filled: the source's torque for every change (the old mixing).
  EXPECT_DOUBLE_EQ(MixAction(AgentKind::kRpl, GearHead::kPrior, c, Obs(), {0.0, 1}, true).torque_nm,
                   4000);
  // The source-only action under each head.
  EXPECT_EQ(SourceOnlyAction(GearHead::kSummed, 1).gear, 1);
  EXPECT_EQ(SourceOnlyAction(GearHead::kPrior, 1).gear, 2);
  EXPECT_EQ(SourceOnlyAction(GearHead::kPrior, -1).gear, 0);
}

void SetTorques(VehicleObservation* v, double down, double stay, double up) {
  v->source_torque_for_change_nm[0] = down;
  v->source_torque_for_change_nm[1] = stay;
  v->source_torque_for_change_nm[2] = up;
}

// The decision interval: the decision's command at its first step; later the residual held on
// the source's current torque, the gear changed once; one transition with the summed reward
// and the product of the discounts.
TEST(HeldActionTest, HoldsTheResidualChangesGearOnceAndSumsTheInterval) {
  ControllerConfig c;
  c.decision_steps = 3;
  const ActingRule rule{AgentKind::kRpl, GearHead::kPrior, c, true};
  VehicleObservation v = Obs();  // source: +1 at 4000 N*m
  SetTorques(&v, 9000, 6000, 4000);
  ActStep down;
  down.action = {0.1, 0};  // a downshift the source did not ask for, +500 N*m
  down.log_prob = -1.5;
  down.command = MixAction(AgentKind::kRpl, GearHead::kPrior, c, v, down.action, true);
  HeldAction h;
  EXPECT_TRUE(h.due());
  h.Start(down, v, c.decision_steps);
  EXPECT_FALSE(h.due());
  EXPECT_EQ(h.Command(rule, v).gear_change, -1);
  EXPECT_DOUBLE_EQ(h.Command(rule, v).torque_nm, 9500);
  h.Record(-0.2, 0.99);
  // The next step: the source asks for +1 again at other torques; the decision holds the gear.
  SetTorques(&v, 8000, 5000, 3000);
  TruckCommand held = h.Command(rule, v);
  EXPECT_EQ(held.gear_change, 0);
  EXPECT_DOUBLE_EQ(held.torque_nm, 5500);
  h.Record(-0.3, 0.99);
  EXPECT_FALSE(h.due());
  h.Record(-0.1, 0.99);
  EXPECT_TRUE(h.due());
  EXPECT_TRUE(h.pending());
  EXPECT_EQ(h.steps(), 3);
  EXPECT_DOUBLE_EQ(h.reward(), -0.6);
  EXPECT_DOUBLE_EQ(h.discount(), 0.99 * 0.99 * 0.99);
  EXPECT_DOUBLE_EQ(h.decision().log_prob, -1.5);
  h.Take();
  EXPECT_FALSE(h.pending());

  // A decision that took the source's change goes on following the source's changes.
  ActStep with_source;
  with_source.action = {0.0, 2};
  with_source.command =
      MixAction(AgentKind::kRpl, GearHead::kPrior, c, v, with_source.action, true);
  h.Start(with_source, v, c.decision_steps);
  h.Record(0.0, 0.99);
  v.source_gear_change = -1;
  EXPECT_EQ(h.Command(rule, v).gear_change, -1);
  EXPECT_DOUBLE_EQ(h.Command(rule, v).torque_nm, 8000);
  // A terminal step zeroes the discount; a run that ends cuts the interval short.
  h.Record(-1.0, 0.0);
  h.Cut();
  EXPECT_TRUE(h.due());
  EXPECT_EQ(h.steps(), 2);
  EXPECT_DOUBLE_EQ(h.discount(), 0.0);

  // RL holds its torque request and makes its gear change once; the source alone (the residual
  // off) is the source at every step.
  EXPECT_EQ(HeldCommand(AgentKind::kRl, c, v, {0.2, 2}, true, false).gear_change, 0);
  EXPECT_DOUBLE_EQ(HeldCommand(AgentKind::kRl, c, v, {0.2, 2}, true, false).torque_nm,
                   0.2 * c.rl_torque_scale_nm);
  const TruckCommand source = HeldCommand(AgentKind::kRpl, c, v, {0.5, 0}, false, false);
  EXPECT_DOUBLE_EQ(source.torque_nm, v.source_torque_nm);
  EXPECT_EQ(source.gear_change, v.source_gear_change);
}

TEST(HeldActionTest, OneStepIntervalsAreThePerStepTransition) {
  ControllerConfig c;
  const ActingRule rule{AgentKind::kRpl, GearHead::kPrior, c, true};
  VehicleObservation v = Obs();
  ActStep s;
  s.action = {-0.2, 1};
  s.command = MixAction(AgentKind::kRpl, GearHead::kPrior, c, v, s.action, true);
  HeldAction h;
  for (int t = 0; t < 4; ++t) {
    ASSERT_TRUE(h.due());
    h.Start(s, v, c.decision_steps);
    EXPECT_DOUBLE_EQ(h.Command(rule, v).torque_nm, s.command.torque_nm);
    h.Record(-0.25, 0.99);
    EXPECT_TRUE(h.due());
    EXPECT_DOUBLE_EQ(h.reward(), -0.25);
    EXPECT_DOUBLE_EQ(h.discount(), 0.99);
  }
}

TEST(ControllerTest, TheDecisionIntervalIsBounded) {
  ControllerConfig c;
  EXPECT_TRUE(c.Validate().ok());
  for (int k : {0, -3, ControllerConfig::kMaxDecisionSteps + 1}) {
    c.decision_steps = k;
    absl::Status s = c.Validate();
    ASSERT_FALSE(s.ok()) << k;
    EXPECT_NE(s.message().find("controller.decision_steps"), std::string::npos) << s;
  }
}

TEST(ControllerTest, AgentKindsParse) {
  EXPECT_EQ(*ParseAgentKind("rl"), AgentKind::kRl);
  EXPECT_EQ(*ParseAgentKind("rpl"), AgentKind::kRpl);
  EXPECT_FALSE(ParseAgentKind("ppo").ok());
}

}  // namespace
}  // namespace rpl::policy
