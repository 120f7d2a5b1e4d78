#include "fleet_sim/gear_oracle.h"

#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/powertrain.h"
#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

// A short trip: launch, cruise at 15 m/s, stop.
std::vector<TrajectoryStep> Trip(const World& w, const VehicleParams& p) {
  std::vector<TrajectoryStep> t;
  double v = 0.0;
  for (int k = 0; k < 1500; ++k) {
    double a = k < 300 ? 0.5 * (v < 15.0) : (k > 1200 ? -0.6 * (v > 0.0) : 0.0);
    t.push_back({v, a, RoadLoadN(p, v, 0.0, 1.0)});
    v = std::max(0.0, v + a * w.config().dt_s);
  }
  return t;
}

TEST(GearOracleTest, PlanIsFeasibleAndNeverWorseThanTheSourceGears) {
  auto world = MakeWorld();
  Fleet fleet(world, {VehicleSpec()}, false);
  const VehicleParams& p = fleet.params(0);
  const auto trip = Trip(*world, p);
  GearPlan plan = PlanGears(*world, p, 1, trip, 0.04);
  ASSERT_EQ(plan.gear_change.size(), trip.size());
  // Replay the plan: every change is one step, every gear feasible and able to deliver.
  int g = 1;
  double fuel = 0.0;
  for (size_t k = 0; k < trip.size(); ++k) {
    ASSERT_LE(std::abs(plan.gear_change[k]), 1);
    const int next = SaturateGear(*world, g, plan.gear_change[k], trip[k].speed_mps);
    ASSERT_EQ(next - g, plan.gear_change[k]) << "step " << k;
    g = next;
    double torque = InverseDynamicsTorqueNm(*world, p, g, trip[k].speed_mps, trip[k].accel_mps2,
                                            trip[k].road_load_n);
    PowertrainPoint pt = ApplyTorque(*world, g, trip[k].speed_mps, torque);
    if (torque > 0) {
      ASSERT_NEAR(pt.wheel_torque_nm, torque, 1e-6 * torque) << "step " << k;
    }
    fuel += pt.fuel_rate_g_per_s * world->config().dt_s;
  }
  EXPECT_NEAR(fuel, plan.fuel_g, 1e-6 * fuel);
  // The source's greedy gears on the same trip, for comparison.
  int gs = 1, source_shifts = 0;
  double source_fuel = 0.0;
  for (const TrajectoryStep& s : trip) {
    SourceAction a = FuelOptimalSourceAction(*world, p, gs, s.speed_mps, s.accel_mps2, s.road_load_n);
    const int next_gs = SaturateGear(*world, gs, a.gear_change, s.speed_mps);
    source_shifts += next_gs != gs;
    gs = next_gs;
    source_fuel += ApplyTorque(*world, gs, s.speed_mps, a.torque_nm).fuel_rate_g_per_s *
                   world->config().dt_s;
  }
  // The plan minimises fuel plus the shift cost: no gear sequence costs less.
  EXPECT_LE(plan.fuel_g + 0.04 * plan.shifts, source_fuel + 0.04 * source_shifts + 1e-9);
}

TEST(GearOracleTest, AHigherShiftCostMeansFewerShifts) {
  auto world = MakeWorld();
  Fleet fleet(world, {VehicleSpec()}, false);
  const auto trip = Trip(*world, fleet.params(0));
  GearPlan cheap = PlanGears(*world, fleet.params(0), 1, trip, 0.0);
  GearPlan dear = PlanGears(*world, fleet.params(0), 1, trip, 5.0);
  EXPECT_LE(dear.shifts, cheap.shifts);
  EXPECT_LE(cheap.fuel_g, dear.fuel_g + 1e-9);
}

// On the training cycle the oracle keeps the baseline's trajectory and bounds what gears alone
// can save: a little, never a loss.
TEST(GearOracleTest, OracleOnFtpHuddsTracksExactlyAndBurnsLessThanTheBaseline) {
  EvalOptions o;
  o.runs = 2;
  o.noise = true;
  auto base = RunEvaluation(PaperSimConfig(), o);
  o.policy = BuiltinPolicy::kGearOracle;
  auto oracle = RunEvaluation(PaperSimConfig(), o);
  ASSERT_TRUE(base.ok() && oracle.ok());
  EXPECT_EQ(oracle->policy, "gear-oracle");
  EXPECT_EQ(oracle->collisions, 0);
  EXPECT_LT(oracle->accel_rmse, 0.01);
  EXPECT_NEAR(oracle->distance_km_mean, base->distance_km_mean, 1e-3);
  EXPECT_GT(oracle->mpg_mean, base->mpg_mean);
  EXPECT_LT(oracle->mpg_mean, base->mpg_mean * 1.02);
}

}  // namespace
}  // namespace rpl::fleet_sim
