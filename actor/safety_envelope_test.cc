#include "actor/safety_envelope.h"

#include <cmath>
#include <limits>

#include "gtest/gtest.h"

namespace rpl::actor {
namespace {

using policy::AgentKind;

TEST(SafetyEnvelopeTest, InsideTheBoundsNothingChanges) {
  SafetyConfig s;
  EnvelopeClamps hit;
  auto cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, 1000.0, 3, 10, {5000.0, 1}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 5000.0);
  EXPECT_EQ(cmd.gear_change, 1);
  EXPECT_FALSE(hit.residual || hit.torque || hit.gear);
}

TEST(SafetyEnvelopeTest, ClampsTheResidualThenTheAppliedTorque) {
  SafetyConfig s{.max_residual_torque_nm = 1000, .min_torque_nm = -2000, .max_torque_nm = 2500};
  EnvelopeClamps hit;
  auto cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, 800.0, 3, 10, {1e9, 0}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 1800.0);
  EXPECT_TRUE(hit.residual);
  EXPECT_FALSE(hit.torque);
  cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, 2400.0, 3, 10, {1e9, 0}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 2500.0);
  EXPECT_TRUE(hit.residual && hit.torque);
  EXPECT_DOUBLE_EQ(hit.residual_nm, 1000.0);  // the policy's part, before the torque bound
  // RL: no residual, only the bounds.
  cmd = ApplySafetyEnvelope(s, AgentKind::kRl, 0.0, 3, 10, {-1e9, 0}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, -2000.0);
  EXPECT_FALSE(hit.residual);
  EXPECT_TRUE(hit.torque);
  // Not a number: the source torque.
  cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, 700.0, 3, 10,
                            {std::numeric_limits<double>::quiet_NaN(), 0}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 700.0);
  EXPECT_TRUE(hit.torque);
}

TEST(SafetyEnvelopeTest, GearChangesStayOneStepAndInsideTheGearbox) {
  SafetyConfig s;
  EnvelopeClamps hit;
  EXPECT_EQ(ApplySafetyEnvelope(s, AgentKind::kRl, 0, 3, 10, {0, 2}, &hit).gear_change, 1);
  EXPECT_TRUE(hit.gear);
  EXPECT_EQ(ApplySafetyEnvelope(s, AgentKind::kRl, 0, 3, 10, {0, -5}, &hit).gear_change, -1);
  EXPECT_EQ(ApplySafetyEnvelope(s, AgentKind::kRl, 0, 10, 10, {0, 1}, &hit).gear_change, 0);
  EXPECT_TRUE(hit.gear);
  EXPECT_EQ(ApplySafetyEnvelope(s, AgentKind::kRl, 0, 1, 10, {0, -1}, &hit).gear_change, 0);
  EXPECT_EQ(ApplySafetyEnvelope(s, AgentKind::kRl, 0, 1, 10, {0, 1}, &hit).gear_change, 1);
  EXPECT_FALSE(hit.gear);
}

// When the driver brakes hard or a collision is near, the source's torque caps the command: a
// residual may add braking, never remove it.
TEST(SafetyEnvelopeTest, TheDriversBrakingIsAFloor) {
  SafetyConfig s;
  EnvelopeClamps hit;
  const DriverContext hard{-1.5, 80.0, 0.0};
  auto cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, -4000.0, 6, 10, {-1000.0, 0}, &hit, &hard);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, -4000.0);
  EXPECT_TRUE(hit.driver);
  cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, -4000.0, 6, 10, {-6000.0, 0}, &hit, &hard);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, -6000.0);  // more braking is kept
  EXPECT_FALSE(hit.driver);
  // A short time to collision (20 m at 8 m/s closing: 2.5 s) with the driver not braking yet.
  const DriverContext closing{-0.2, 20.0, 8.0};
  cmd = ApplySafetyEnvelope(s, AgentKind::kRl, 500.0, 6, 10, {3000.0, 0}, &hit, &closing);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, 500.0);
  EXPECT_TRUE(hit.driver);
  // Far and not braking: no floor; nor without a driver context.
  const DriverContext calm{-0.2, 100.0, 8.0};
  cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, -4000.0, 6, 10, {-1000.0, 0}, &hit, &calm);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, -1000.0);
  EXPECT_FALSE(hit.driver);
  cmd = ApplySafetyEnvelope(s, AgentKind::kRpl, -4000.0, 6, 10, {-1000.0, 0}, &hit);
  EXPECT_DOUBLE_EQ(cmd.torque_nm, -1000.0);
}

TEST(SafetyEnvelopeTest, ValidateNamesTheField) {
  SafetyConfig s;
  EXPECT_TRUE(s.Validate().ok());
  s.max_torque_nm = s.min_torque_nm;
  EXPECT_NE(s.Validate().message().find("safety.max_torque_nm"), std::string::npos);
  s = {};
  s.max_residual_torque_nm = 0;
  EXPECT_NE(s.Validate().message().find("safety.max_residual_torque_nm"), std::string::npos);
  s = {};
  s.max_policy_age_s = -1;
  EXPECT_NE(s.Validate().message().find("safety.max_policy_age_s"), std::string::npos);
  s = {};
  s.driver_brake_threshold_mps2 = 0.5;
  EXPECT_NE(s.Validate().message().find("safety.driver_brake_threshold_mps2"), std::string::npos);
  s = {};
  s.driver_ttc_limit_s = -1;
  EXPECT_NE(s.Validate().message().find("safety.driver_ttc_limit_s"), std::string::npos);
}

}  // namespace
}  // namespace rpl::actor
