#include "fleet_sim/engine.h"

#include <cmath>
#include <numbers>

#include "common/csv.h"
#include "common/data_dir.h"
#include "fleet_sim/test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

const EngineModel& Engine() {
  static const EngineModel* engine = [] {
    auto e = EngineModel::Load(EngineConfig());
    EXPECT_TRUE(e.ok()) << e.status();
    return new EngineModel(std::move(e).value());
  }();
  return *engine;
}

TEST(EngineTest, FuelRateRisesWithTorqueAtEverySpeedAfterTheRepair) {
  const EngineModel& e = Engine();
  for (double rpm = e.idle_rpm(); rpm <= e.governed_rpm(); rpm += 5.0) {
    const double t_mot = e.MotoringTorqueNm(rpm);
    const double t_max = e.MaxTorqueNm(rpm);
    EXPECT_EQ(e.FuelRateGPerS(rpm, t_mot), 0.0) << rpm;
    double prev = e.FuelRateGPerS(rpm, t_mot);
    for (double t = t_mot + 1.0; t <= t_max; t += 1.0) {
      double f = e.FuelRateGPerS(rpm, t);
      ASSERT_GT(f, prev) << "fuel does not rise at " << rpm << " rpm, " << t << " N*m";
      prev = f;
    }
  }
}

TEST(EngineTest, EveryGridColumnRisesStrictlyFromTheMotoringPoint) {
  const EngineModel& e = Engine();
  for (int i = 0; i < e.num_speeds(); ++i) {
    double rpm = e.grid_rpm(i);
    for (int j = 1; j < e.num_torques(); ++j) {
      double t = e.grid_torque_nm(j);
      if (t <= e.MotoringTorqueNm(rpm) + 20.0 || t > e.MaxTorqueNm(rpm) + 20.0) continue;
      EXPECT_GT(e.grid_fuel_g_per_s(i, j), e.grid_fuel_g_per_s(i, j - 1)) << rpm << " " << t;
    }
  }
}

TEST(EngineTest, CleanRegionKeepsTheSourceMapExceptTheDips) {
  const EngineModel& e = Engine();
  auto map = ReadNumericCsv(ResolveDataPath("engine/cat3126e_fuel_map.csv"),
                            {"rpm", "torque_nm", "fuel_g_per_s"});
  ASSERT_TRUE(map.ok());
  int identical = 0, compared = 0;
  for (const auto& row : map->rows) {
    double rpm = row[0], t = row[1];
    if (t < 101.0 || t > e.MaxTorqueNm(rpm)) continue;
    ++compared;
    double f = e.FuelRateGPerS(rpm, t);
    EXPECT_NEAR(f, row[2], 0.2) << rpm << " " << t;
    identical += std::abs(f - row[2]) < 2e-3;
  }
  EXPECT_GT(compared, 3000);
  EXPECT_GT(identical, compared * 9 / 10);
  EXPECT_GT(e.repair_report().dip_cells_changed, 0);
  EXPECT_LT(e.repair_report().max_dip_change_g_per_s, 0.2);
}

TEST(EngineTest, MotoringTorqueFollowsTheFmepModel) {
  const EngineModel& e = Engine();
  EngineConfig c;
  for (double rpm : {700.0, 1400.0, 2400.0}) {
    double sp = 2 * c.stroke_m * rpm / 60;
    double fmep_pa =
        1e3 * (c.fmep_c0_kpa + c.fmep_c1_kpa_per_mps * sp + c.fmep_c2_kpa_per_mps2 * sp * sp);
    double expected = -fmep_pa * c.displacement_l * 1e-3 / (4 * std::numbers::pi);
    EXPECT_NEAR(e.MotoringTorqueNm(rpm), expected, 0.5) << rpm;
  }
  // About 0.1 MPa at idle and 0.2 MPa at the governed speed, not ADVISOR's 1.0 MPa.
  EXPECT_NEAR(e.MotoringTorqueNm(700), -57, 3);
  EXPECT_NEAR(e.MotoringTorqueNm(2400), -128, 3);
}

TEST(EngineTest, FullLoadLimitsTheTorqueUsedForFuel) {
  const EngineModel& e = Engine();
  EXPECT_NEAR(e.MaxTorqueNm(1440), 1085, 2);
  EXPECT_NEAR(e.PeakTorqueNm(), 1085, 1);
  EXPECT_EQ(e.FuelRateGPerS(1440, 5000), e.FuelRateGPerS(1440, e.MaxTorqueNm(1440)));
}

TEST(EngineTest, IdleAndEfficiencyArePlausible) {
  const EngineModel& e = Engine();
  EXPECT_EQ(e.idle_rpm(), 700);
  EXPECT_EQ(e.governed_rpm(), 2400);
  EXPECT_GT(e.IdleFuelGPerS(), 0.1);
  EXPECT_LT(e.IdleFuelGPerS(), 0.5);
  const EngineRepairReport& r = e.repair_report();
  EXPECT_NEAR(r.min_bsfc_g_per_kwh, 203, 2);
  EXPECT_GT(r.willans_efficiency_min, 0.25);
  EXPECT_LT(r.willans_efficiency_max, 0.55);
}

TEST(EngineTest, GovernedSpeedBeyondTheMapIsRejected) {
  EngineConfig c;
  c.governed_rpm = 3000;
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("engine.governed_rpm (3000)"));
}

TEST(EngineTest, MalformedMapNamesFileAndLine) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv", "rpm,torque_nm,fuel_g_per_s\n700,1,0.1\n700,21,x\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr(c.fuel_map + ":3:"));
}

TEST(EngineTest, IncompleteGridIsRejected) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv",
                         "rpm,torque_nm,fuel_g_per_s\n700,1,0.1\n700,101,1\n700,201,2\n"
                         "900,1,0.1\n900,101,1\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("not a full grid"));
}

// Found by fuzz/engine_map_fuzz.cc (fuzz/corpus/engine_map/regression_torque_step_1e-9): a
// torque step of 1e-9 N*m made the row count overflow an int (undefined behaviour) on its way
// to an allocation of 10^11 rows per speed.
TEST(EngineTest, TooFineATorqueStepIsAnErrorNotAHugeGrid) {
  TempDir dir;
  EngineConfig c;
  c.fuel_map = dir.Write("map.csv",
                         "rpm,torque_nm,fuel_g_per_s\n699,100.999999999,1\n699,101,2\n"
                         "699,101.000000001,3\n2401,100.999999999,1\n2401,101,2\n"
                         "2401,101.000000001,3\n");
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr(c.fuel_map + ": torque step"));
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("is too fine"));
}

TEST(EngineTest, MissingFullLoadFileIsNamed) {
  EngineConfig c;
  c.full_load = "/nonexistent/full_load.csv";
  auto e = EngineModel::Load(c);
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()), HasSubstr("/nonexistent/full_load.csv"));
}

}  // namespace
}  // namespace rpl::fleet_sim
