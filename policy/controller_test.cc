#include "policy/controller.h"

#include "gtest/gtest.h"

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
  return v;
}

TEST(ControllerTest, ObservationsAreScaledStateAndSourceActions) {
  ControllerConfig c;
  float rl[4], rpl[6];
  BuildObservation(AgentKind::kRl, c, Obs(), rl);
  BuildObservation(AgentKind::kRpl, c, Obs(), rpl);
  EXPECT_FLOAT_EQ(rl[0], 0.5f);
  EXPECT_FLOAT_EQ(rl[1], 0.25f);
  EXPECT_FLOAT_EQ(rl[2], -0.5f);
  EXPECT_FLOAT_EQ(rl[3], 1.0f);  // top gear
  for (int k = 0; k < 4; ++k) EXPECT_EQ(rl[k], rpl[k]);
  EXPECT_FLOAT_EQ(rpl[4], 0.2f);
  EXPECT_FLOAT_EQ(rpl[5], 1.0f);
  EXPECT_EQ(ObservationSize(AgentKind::kRl), 4);
  EXPECT_EQ(ObservationSize(AgentKind::kRpl), 6);
}

TEST(ControllerTest, RlActionIsAppliedAsItIsWithinItsRange) {
  ControllerConfig c;
  TruckCommand cmd = MixAction(AgentKind::kRl, c, Obs(), {0.2, 0}, true);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 0.2 * c.rl_torque_scale_nm);
  EXPECT_EQ(cmd.gear_change, -1);
  EXPECT_DOUBLE_EQ(MixAction(AgentKind::kRl, c, Obs(), {7.0, 1}, true).torque_nm,
                   c.rl_torque_scale_nm);
}

TEST(ControllerTest, ResidualIsAddedToTheSourceOnlyOnceActive) {
  ControllerConfig c;
  TruckCommand off = MixAction(AgentKind::kRpl, c, Obs(), {0.5, 0}, false);
  EXPECT_DOUBLE_EQ(off.torque_nm, 4000);
  EXPECT_EQ(off.gear_change, 1);
  TruckCommand on = MixAction(AgentKind::kRpl, c, Obs(), {-0.5, 0}, true);
  EXPECT_DOUBLE_EQ(on.torque_nm, 4000 - 0.5 * c.rpl_torque_scale_nm);
  EXPECT_EQ(on.gear_change, 0);  // +1 source, -1 residual
  EXPECT_EQ(MixAction(AgentKind::kRpl, c, Obs(), {0, 2}, true).gear_change, 1);  // limited
}

TEST(ControllerTest, AgentKindsParse) {
  EXPECT_EQ(*ParseAgentKind("rl"), AgentKind::kRl);
  EXPECT_EQ(*ParseAgentKind("rpl"), AgentKind::kRpl);
  EXPECT_FALSE(ParseAgentKind("ppo").ok());
}

}  // namespace
}  // namespace rpl::policy
