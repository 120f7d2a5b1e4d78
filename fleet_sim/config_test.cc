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

TEST(SimConfigTest, ShippedConfigLoads) {
  auto c = LoadSimConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/sim.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->vehicle.mass_kg, SimConfig().vehicle.mass_kg);
}

}  // namespace
}  // namespace rpl::fleet_sim
