// The truck model against hand-derived physics, and the baseline's Table 2 behaviour.
#include <cmath>

#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

// Analytic road load of the Table 1 truck, N.
double AnalyticRoadLoad(double v, double grade_pct = 0.0) {
  double psi = std::atan(grade_pct / 100.0);
  return 9070 * 9.81 * (0.015 * std::cos(psi) + std::sin(psi)) + 0.5 * 1.225 * 0.8 * 7.71 * v * v;
}

double EffectiveMass(const World& w, int gear) {
  const double r = 0.498;
  double i = w.gearbox().OverallRatio(gear);
  return 9070 + 40.0 / (r * r) + 1.2 * i * i / (r * r);
}

// One step of a single truck from (v, gear) with a wheel-torque request; returns A_e.
double StepOnce(std::shared_ptr<const World> w, double v, int gear, double torque, StepOutputs* out,
                int gear_change = 0) {
  Fleet fleet(w, MakeFleetSpecs(w->config(), 1, 1, 1, false), false);
  fleet.SetState(0, v, gear, 100.0);
  fleet.Step(&torque, &gear_change, out);
  return fleet.accel_mps2(0);
}

TEST(PhysicsTest, CoastDownDecelerationEqualsAnalyticRoadLoad) {
  auto w = MakeWorld();
  StepOutputs out;
  for (double v : {5.0, 12.0, 20.0, 27.0}) {
    for (int gear = 1; gear <= 10; ++gear) {
      if (!w->GearFeasible(gear, v) || v * w->rpm_per_mps(gear) < 700) continue;
      double a = StepOnce(w, v, gear, 0.0, &out);
      EXPECT_NEAR(a, -AnalyticRoadLoad(v) / EffectiveMass(*w, gear), 1e-9) << v << " " << gear;
      EXPECT_EQ(out.applied_torque_nm[0], 0.0);
    }
  }
}

TEST(PhysicsTest, CoastDownOnAGradeAddsWeightTimesSine) {
  TempDir dir;
  SimConfig c = PaperSimConfig();
  c.grade_profile = dir.Write("grade.csv", "position_m,grade_pct\n0,2\n10000,2\n");
  auto w = MakeWorld("ftp75", c);
  StepOutputs out;
  double a = StepOnce(w, 20.0, 9, 0.0, &out);
  EXPECT_NEAR(a, -AnalyticRoadLoad(20.0, 2.0) / EffectiveMass(*w, 9), 1e-9);
}

TEST(PhysicsTest, SteadyCruiseTorqueEqualsRoadLoad) {
  auto w = MakeWorld();
  StepOutputs out;
  for (double v : {8.0, 15.0, 25.0}) {
    for (int gear = 4; gear <= 10; ++gear) {
      if (!w->GearFeasible(gear, v) || v * w->rpm_per_mps(gear) < 700) continue;
      double t = InverseDynamicsTorqueNm(*w, w->nominal_params(), gear, v, 0.0,
                                         RoadLoadN(w->nominal_params(), v, 0, 1));
      EXPECT_NEAR(t, 0.498 * AnalyticRoadLoad(v), 1e-6);
      double a = StepOnce(w, v, gear, t, &out);
      EXPECT_NEAR(a, 0.0, 1e-9) << v << " " << gear;
    }
  }
}

TEST(PhysicsTest, InvertedTorqueReproducesTheDesiredAccelerationWhenNotSaturated) {
  auto w = MakeWorld();
  StepOutputs out;
  int checked = 0;
  for (double v = 1.0; v <= 28.0; v += 1.5) {
    for (int gear = 1; gear <= 10; ++gear) {
      if (!w->GearFeasible(gear, v)) continue;
      for (double a_des : {-1.8, -0.7, 0.0, 0.4, 1.0}) {
        double t = InverseDynamicsTorqueNm(*w, w->nominal_params(), gear, v, a_des,
                                           RoadLoadN(w->nominal_params(), v, 0, 1));
        PowertrainPoint pt = ApplyTorque(*w, gear, v, t);
        if (std::abs(pt.wheel_torque_nm - t) > 1e-9) continue;  // saturated
        EXPECT_NEAR(StepOnce(w, v, gear, t, &out), a_des, 1e-9) << v << " " << gear;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 150);
}

TEST(PhysicsTest, TorqueIsSaturatedByTheFullLoadCurve) {
  auto w = MakeWorld();
  PowertrainPoint pt = ApplyTorque(*w, 6, 10.0, 1e6);
  EXPECT_NEAR(pt.engine_torque_nm, w->engine().MaxTorqueNm(pt.engine_rpm), 1e-9);
  EXPECT_NEAR(pt.wheel_torque_nm, pt.engine_torque_nm * w->gearbox().OverallRatio(6) * 0.9, 1e-6);
}

TEST(PhysicsTest, NegativeTorqueGoesToEngineBrakingFirstThenServiceBrakes) {
  auto w = MakeWorld();
  const int gear = 6;
  const double v = 12.0;
  PowertrainPoint light = ApplyTorque(*w, gear, v, -300.0);
  EXPECT_EQ(light.brake_torque_nm, 0.0);
  EXPECT_NEAR(light.wheel_torque_nm, -300.0, 1e-9);
  PowertrainPoint hard = ApplyTorque(*w, gear, v, -20000.0);
  EXPECT_NEAR(hard.engine_torque_nm, w->engine().MotoringTorqueNm(hard.engine_rpm), 1e-9);
  EXPECT_LT(hard.brake_torque_nm, 0.0);
  EXPECT_NEAR(hard.wheel_torque_nm, -20000.0, 1e-6);
  EXPECT_EQ(hard.fuel_rate_g_per_s, 0.0);  // fuel cut at the motoring limit
  PowertrainPoint beyond = ApplyTorque(*w, gear, v, -1e7);
  EXPECT_NEAR(beyond.brake_torque_nm, -w->config().vehicle.max_brake_torque_nm, 1e-9);
  // Below idle in first gear the clutch slips: no engine braking.
  PowertrainPoint slipping = ApplyTorque(*w, 1, 0.3, -1000.0);
  EXPECT_FALSE(slipping.engaged);
  EXPECT_NEAR(slipping.brake_torque_nm, -1000.0, 1e-9);
  EXPECT_EQ(slipping.engine_rpm, 700.0);
  EXPECT_NEAR(slipping.fuel_rate_g_per_s, w->engine().IdleFuelGPerS(), 1e-12);
}

TEST(PhysicsTest, GearsRespectTheEngineSpeedLimitsAndChangeOneAtATime) {
  auto w = MakeWorld();
  for (double v = 0.0; v <= 38.0; v += 0.25) {
    for (int gear = 1; gear <= 10; ++gear) {
      for (int request : {-3, -1, 0, 1, 3}) {
        int g = SaturateGear(*w, gear, request, v);
        ASSERT_LE(std::abs(g - gear), 1);
        if (w->GearFeasible(gear, v)) {
          ASSERT_TRUE(w->GearFeasible(g, v)) << v << " " << gear << " " << request;
        }
      }
    }
  }
  EXPECT_FALSE(w->GearFeasible(10, 5.0));  // below idle
  EXPECT_FALSE(w->GearFeasible(1, 20.0));  // above the governed speed
  EXPECT_TRUE(w->GearFeasible(1, 0.0));    // clutch slip
}

TEST(PhysicsTest, BaselineRunKeepsTheEngineInsideItsLimits) {
  auto w = MakeWorld();
  Fleet fleet(w, MakeFleetSpecs(w->config(), 1, 1, 3, true), false);
  StepOutputs out;
  double torque;
  int gear_change;
  while (!fleet.all_finished()) {
    int g0 = fleet.gear(0);
    fleet.SourceActions(&torque, &gear_change);
    fleet.Step(&torque, &gear_change, &out);
    ASSERT_LE(std::abs(fleet.gear(0) - g0), 1);
    ASSERT_GE(out.engine_rpm[0], 700.0 - 1e-9);
    ASSERT_LE(out.engine_rpm[0], 2400.0 + 1e-9);
    ASSERT_LE(out.engine_torque_nm[0], w->engine().MaxTorqueNm(out.engine_rpm[0]) + 1e-9);
  }
}

TEST(PhysicsTest, BaselineNeverCollidesOnAnyCycleWithOrWithoutNoise) {
  for (const std::string& cycle : KnownCycleNames()) {
    for (bool noise : {false, true}) {
      EvalOptions o;
      o.cycle = cycle;
      o.runs = noise ? 8 : 1;
      o.noise = noise;
      o.seed = 11;
      auto r = RunEvaluation(SimConfig(), o);
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_EQ(r->collisions, 0) << cycle << (noise ? " noisy" : "");
      EXPECT_GT(r->min_gap_m, 0.5) << cycle;
    }
  }
}

TEST(PhysicsTest, BaselineOnFtpHuddsIsATable2Row) {
  EvalOptions o;
  o.runs = 25;
  o.noise = true;
  auto r = RunEvaluation(SimConfig(), o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GT(r->mpg_mean, 5.0);
  EXPECT_LT(r->mpg_mean, 10.0);
  EXPECT_GT(r->mpg_std, 0.0);
  EXPECT_LT(r->accel_rmse, 0.6);
  EXPECT_GT(r->shifts_mean, 100);
  // The truck drives the route: its distance matches the lead's trace within 0.5 %.
  EvalOptions quiet;
  auto q = RunEvaluation(SimConfig(), quiet);
  ASSERT_TRUE(q.ok());
  EXPECT_NEAR(q->distance_km_mean, q->cycle_distance_km, 0.005 * q->cycle_distance_km);
  EXPECT_NEAR(q->cycle_distance_km, 17.769 + 8.935, 0.005 * 26.7);
}

TEST(PhysicsTest, FuelOptimalGearsBeatAFixedShiftSchedule) {
  EvalOptions o;
  o.runs = 5;
  o.noise = true;
  auto optimal = RunEvaluation(PaperSimConfig(), o);
  o.policy = BuiltinPolicy::kShiftSchedule;
  auto schedule = RunEvaluation(PaperSimConfig(), o);
  ASSERT_TRUE(optimal.ok() && schedule.ok());
  EXPECT_GT(optimal->mpg_mean, schedule->mpg_mean * 1.01)
      << optimal->mpg_mean << " vs " << schedule->mpg_mean;
}

}  // namespace
}  // namespace rpl::fleet_sim
