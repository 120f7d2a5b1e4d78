#include "fleet_sim/cycle.h"

#include "fleet_sim/test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

constexpr double kCap = 105.0 / 3.6;

// Distances and durations from data/PROVENANCE.md.
struct Expected {
  const char* name;
  double distance_km;
  double duration_s;
};
constexpr Expected kExpected[] = {
    {"udds", 11.99, 1369},          {"ftp75", 17.77, 1874},       {"hudds", 8.935, 1060},
    {"wltc_class3b", 23.266, 1800}, {"artemis_urban", 4.87, 993}, {"artemis_road", 17.27, 1081},
    {"hwfet", 16.5, 765},           {"us06", 12.888, 600},
};

TEST(CycleTest, DistancesMatchProvenanceWithinHalfAPercent) {
  for (const Expected& e : kExpected) {
    auto c = ResolveCycle(e.name, kCap);
    ASSERT_TRUE(c.ok()) << c.status();
    EXPECT_NEAR(c->DistanceM() / 1000.0, e.distance_km, 0.005 * e.distance_km) << e.name;
    EXPECT_EQ(c->duration_s(), e.duration_s) << e.name;
  }
}

TEST(CycleTest, FtpPlusHuddsIs2934Seconds) {
  auto c = ResolveCycle("ftp75+hudds", kCap);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->duration_s(), 2934.0);
  EXPECT_EQ(c->name(), "ftp75+hudds");
  EXPECT_NEAR(c->DistanceM(), 17769 + 8935, 10);
}

TEST(CycleTest, InterpolatesLinearlyBetweenSamples) {
  DriveCycle c("t", 1.0, {0.0, 2.0, 2.0, 0.0});
  EXPECT_DOUBLE_EQ(c.SpeedAt(0.2), 0.4);
  EXPECT_DOUBLE_EQ(c.SpeedAt(1.6), 2.0);
  EXPECT_DOUBLE_EQ(c.SpeedAt(2.5), 1.0);
  EXPECT_DOUBLE_EQ(c.SpeedAt(9.0), 0.0);
}

TEST(CycleTest, HeavyDutyWltcIsCappedAtTheGovernedSpeed) {
  auto raw = ResolveCycle("wltc_class3b", kCap);
  auto hd = ResolveCycle("wltc3b_hd", kCap);
  ASSERT_TRUE(raw.ok() && hd.ok());
  EXPECT_GT(raw->max_speed_mps(), kCap);
  EXPECT_DOUBLE_EQ(hd->max_speed_mps(), kCap);
  EXPECT_EQ(hd->duration_s(), raw->duration_s());
}

TEST(CycleTest, EveryShippedCycleResolves) {
  std::vector<std::string> names = KnownCycleNames();
  EXPECT_GE(names.size(), 9u);
  for (const std::string& n : names) EXPECT_TRUE(ResolveCycle(n, kCap).ok()) << n;
}

TEST(CycleTest, UserCsvFileLoads) {
  TempDir dir;
  std::string p = dir.Write("mine.csv", "time_s,speed_mps\n0,0\n0.5,1\n1.0,2\n1.5,0\n");
  auto c = ResolveCycle(p, kCap);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->sample_period_s(), 0.5);
  EXPECT_DOUBLE_EQ(c->SpeedAt(0.75), 1.5);
}

TEST(CycleTest, UnknownNameListsTheKnownCycles) {
  auto c = ResolveCycle("ftp75+nonesuch", kCap);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()),
              HasSubstr("unknown cycle 'nonesuch': known cycles are artemis_road"));
}

TEST(CycleTest, MalformedFilesNameTheLine) {
  TempDir dir;
  struct Case {
    const char* text;
    const char* error;
  } cases[] = {
      {"time_s,speed_mps\n0,0\n1,1\n3,1\n", ":4: time_s 3 breaks the uniform sample period"},
      {"time_s,speed_mps\n0,0\n1,-1\n", ":3: speed_mps -1 must be in [0, 100]"},
      {"time_s,speed_mps\n0,0\n1,abc\n", ":3: column 'speed_mps' value 'abc'"},
      {"time_s,speed_mps\n1,0\n2,1\n", ":2: time_s must start at 0"},
      {"t,v\n0,0\n", ":1: header is 't,v'"},
  };
  for (const Case& c : cases) {
    std::string p = dir.Write("bad.csv", c.text);
    auto r = LoadCycleFile(p);
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_THAT(std::string(r.status().message()), HasSubstr(p + c.error));
  }
}

TEST(CycleTest, MissingFileIsNotFound) {
  EXPECT_TRUE(absl::IsNotFound(ResolveCycle("/nonexistent/c.csv", kCap).status()));
}

}  // namespace
}  // namespace rpl::fleet_sim
