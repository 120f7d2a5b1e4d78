#include "fleet_sim/gearbox.h"

#include "fleet_sim/test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

TEST(GearboxTest, DefaultIsRtlo12610bWithTheDs402Axle) {
  auto gb = LoadGearbox(TransmissionConfig());
  ASSERT_TRUE(gb.ok()) << gb.status();
  ASSERT_EQ(gb->num_gears(), 10);
  EXPECT_EQ(gb->ratios.front(), 11.706);
  EXPECT_EQ(gb->ratios.back(), 0.74);
  EXPECT_EQ(gb->final_drive_ratio, 4.33);
  EXPECT_DOUBLE_EQ(gb->OverallRatio(1), 11.706 * 4.33);
}

TEST(GearboxTest, AnyShippedGearboxIsSelectableByName) {
  TransmissionConfig c;
  c.gearbox = "rockwell_rm10145a";
  auto gb = LoadGearbox(c);
  ASSERT_TRUE(gb.ok()) << gb.status();
  EXPECT_EQ(gb->ratios.front(), 15.02);
  EXPECT_EQ(gb->final_drive_ratio, 2.80);
}

TEST(GearboxTest, ConfiguredFinalDriveWins) {
  TransmissionConfig c;
  c.final_drive_ratio = 3.7;
  auto gb = LoadGearbox(c);
  ASSERT_TRUE(gb.ok());
  EXPECT_EQ(gb->final_drive_ratio, 3.7);
}

TEST(GearboxTest, UnknownNameListsTheShippedGearboxes) {
  TransmissionConfig c;
  c.gearbox = "nope";
  auto gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()),
              HasSubstr("unknown gearbox 'nope': known gearboxes are eaton_fuller_rt11710b"));
}

TEST(GearboxTest, RatiosMustFall) {
  TempDir dir;
  TransmissionConfig c;
  c.gearbox = dir.Write("bad.csv", "gear,ratio\n1,5\n2,6\n");
  c.final_drive_ratio = 4;
  auto gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()),
              HasSubstr(c.gearbox + ":3: ratio 6 must be > 0 and below the previous gear's"));
}

// Found by fuzz/gearbox_fuzz.cc (fuzz/corpus/gearbox/regression_ratio_1e308): ratios of
// 1e308 were accepted and made the overall ratio (and the engine speed) infinite.
TEST(GearboxTest, ImplausiblyLargeRatiosAreRejected) {
  TempDir dir;
  TransmissionConfig c;
  c.gearbox = dir.Write("huge.csv", "gear,ratio\n1,1e308\n2,1e307\n");
  c.final_drive_ratio = 4;
  auto gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()),
              HasSubstr(c.gearbox + ":2: ratio 1e+308 must be <= 100"));
  c.gearbox = dir.Write("mine.csv", "gear,ratio\n1,5\n2,3\n");
  dir.Write("final_drive.csv", "transmission_file,final_drive_ratio,note\nmine.csv,1e300,x\n");
  c.final_drive_ratio = 0;
  gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()), HasSubstr(":2: final_drive_ratio 1e+300 must be <= 100"));
  c.final_drive_ratio = 1e300;
  gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()),
              HasSubstr("transmission.final_drive_ratio (1e+300) must be <= 100"));
}

TEST(GearboxTest, UnlistedGearboxNeedsAFinalDrive) {
  TempDir dir;
  TransmissionConfig c;
  c.gearbox = dir.Write("mine.csv", "gear,ratio\n1,5\n2,3\n");
  dir.Write("final_drive.csv", "transmission_file,final_drive_ratio,note\nother.csv,4,x\n");
  auto gb = LoadGearbox(c);
  ASSERT_FALSE(gb.ok());
  EXPECT_THAT(std::string(gb.status().message()),
              HasSubstr("no final drive for 'mine.csv'; set transmission.final_drive_ratio"));
}

}  // namespace
}  // namespace rpl::fleet_sim
