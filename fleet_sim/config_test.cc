#include "fleet_sim/config.h"

#include "fleet_sim/test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

TEST(SimConfigTest, DefaultsAreTheTable1Truck) {
  SimConfig c;
  EXPECT_EQ(c.vehicle.mass_kg, 9070.0);
  EXPECT_EQ(c.vehicle.frontal_area_m2, 7.71);
  EXPECT_EQ(c.vehicle.drag_coefficient, 0.8);
  EXPECT_EQ(c.vehicle.wheel_radius_m, 0.498);
  EXPECT_EQ(c.vehicle.rolling_resistance, 0.015);
  EXPECT_EQ(c.dt_s, 0.2);
  EXPECT_EQ(c.driver.time_headway_s, 3.0);
  EXPECT_EQ(c.driver.accel_limit_mps2, 2.0);
  EXPECT_TRUE(c.Validate().ok());
}

TEST(SimConfigTest, LoadsOverrides) {
  TempDir dir;
  std::string p = dir.Write("c.yaml",
                            "vehicle:\n  mass_kg: 12000\nreward:\n  w_fuel: 0.8\n"
                            "fleet:\n  mass_kg: [8000, 14000]\n");
  auto c = LoadSimConfig(p);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->vehicle.mass_kg, 12000.0);
  EXPECT_EQ(c->reward.w_fuel, 0.8);
  EXPECT_EQ(c->fleet.mass_kg, (std::vector<double>{8000, 14000}));
  EXPECT_EQ(c->vehicle.frontal_area_m2, 7.71);
}

TEST(SimConfigTest, UnknownKeyIsRejectedWithItsLine) {
  TempDir dir;
  std::string p = dir.Write("c.yaml", "vehicle:\n  mass_kg: 12000\n  mas_kg: 1\n");
  auto c = LoadSimConfig(p);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().message(), p + ":3: unknown key 'vehicle.mas_kg'");
}

TEST(SimConfigTest, OutOfRangeValueNamesTheField) {
  TempDir dir;
  std::string p = dir.Write("c.yaml", "driver:\n  time_headway_s: -3\n");
  auto c = LoadSimConfig(p);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()),
              HasSubstr("driver.time_headway_s (-3) must be > 0"));
}

TEST(SimConfigTest, BadRangeListNamesTheField) {
  TempDir dir;
  std::string p = dir.Write("c.yaml", "fleet:\n  mass_kg: [14000, 8000]\n");
  auto c = LoadSimConfig(p);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("fleet.mass_kg"));
}

TEST(SimConfigTest, WrongTypeNamesFieldAndLine) {
  TempDir dir;
  std::string p = dir.Write("c.yaml", "\nengine:\n  idle_rpm: slow\n");
  auto c = LoadSimConfig(p);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().message(), p + ":3: engine.idle_rpm: expected a number, got 'slow'");
}

// The fields that tell the plants apart.
void ExpectSamePlant(const SimConfig& a, const SimConfig& b) {
  EXPECT_EQ(a.observation, b.observation);
  EXPECT_EQ(a.grade_profile, b.grade_profile);
  EXPECT_EQ(a.transmission.shift_model, b.transmission.shift_model);
  EXPECT_EQ(a.transmission.traction_interruption_s, b.transmission.traction_interruption_s);
  EXPECT_EQ(a.transmission.min_time_between_shifts_s, b.transmission.min_time_between_shifts_s);
  EXPECT_EQ(a.transmission.downshift_after_upshift_s, b.transmission.downshift_after_upshift_s);
  EXPECT_EQ(a.engine.torque_buildup_slow_s, b.engine.torque_buildup_slow_s);
  EXPECT_EQ(a.engine.torque_buildup_fast_s, b.engine.torque_buildup_fast_s);
  EXPECT_EQ(a.source_policy.gear, b.source_policy.gear);
  EXPECT_EQ(a.source_policy.model, b.source_policy.model);
  EXPECT_EQ(a.safety.arbitration, b.safety.arbitration);
  EXPECT_EQ(a.safety.max_headway_s, b.safety.max_headway_s);
  EXPECT_EQ(a.safety.gap_cap_m, b.safety.gap_cap_m);
  EXPECT_EQ(a.reward.tracking, b.reward.tracking);
  EXPECT_EQ(a.reward.w_accel, b.reward.w_accel);
  EXPECT_EQ(a.reward.w_accel_outside, b.reward.w_accel_outside);
  EXPECT_EQ(a.reward.accel_deadband_mps2, b.reward.accel_deadband_mps2);
  EXPECT_EQ(a.reward.w_fuel, b.reward.w_fuel);
  EXPECT_EQ(a.reward.w_corridor, b.reward.w_corridor);
  EXPECT_EQ(a.reward.w_collision, b.reward.w_collision);
  EXPECT_EQ(a.fleet.mass_kg, b.fleet.mass_kg);
  EXPECT_EQ(a.fleet.rolling_resistance, b.fleet.rolling_resistance);
  EXPECT_EQ(a.fleet.drag_coefficient, b.fleet.drag_coefficient);
  EXPECT_EQ(a.fleet.grade_profiles, b.fleet.grade_profiles);
}

TEST(SimConfigTest, ShippedConfigLoads) {
  auto c = LoadSimConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/sim.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->vehicle.mass_kg, SimConfig().vehicle.mass_kg);
  ExpectSamePlant(*c, SimConfig());  // sim.yaml writes the defaults
}

TEST(SimConfigTest, PaperConfigIsPaperSimConfig) {
  auto c = LoadSimConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/sim_paper.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  ExpectSamePlant(*c, PaperSimConfig());
  auto tcu = LoadSimConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/sim_tcu.yaml");
  ASSERT_TRUE(tcu.ok()) << tcu.status();
  EXPECT_EQ(tcu->source_policy.gear, "tcu");
}

TEST(SimConfigTest, EnumeratedKeysNameTheirChoices) {
  TempDir dir;
  auto c = LoadSimConfig(dir.Write("c.yaml", "transmission:\n  shift_model: cvt\n"));
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()),
              HasSubstr("transmission.shift_model 'cvt' must be one of amt, ideal"));
  c = LoadSimConfig(dir.Write("d.yaml", "safety:\n  max_headway_s: 0.5\n"));
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("safety.max_headway_s"));
  c = LoadSimConfig(dir.Write("e.yaml", "fleet:\n  grade_profiles: [flat, nowhere]\n"));
  ASSERT_TRUE(c.ok());  // names are resolved when the world is made
  EXPECT_FALSE(World::Create(*c, {DriveCycle()}).ok());
}

}  // namespace
}  // namespace rpl::fleet_sim
