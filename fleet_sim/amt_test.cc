// The default plant against hand-derived behaviour: AMT traction interruption and TCU timers,
// the torque build-up lag, the nominal-model source with its disturbance observer, the radar
// inputs, the standstill hold, the arbitration, collisions and the headway corridor.
#include <cmath>

#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

// The default plant for one Table 1 truck on a flat road.
SimConfig AmtConfig() {
  SimConfig c;
  c.fleet.mass_kg.clear();
  c.fleet.rolling_resistance.clear();
  c.fleet.drag_coefficient.clear();
  c.fleet.grade_profiles.clear();
  return c;
}

// A lead driving at a constant speed (a cycle file in `dir`), so that SetState() starts the
// truck following it in a steady state.
std::string SteadyCycle(const TempDir& dir, double v_mps) {
  std::string csv = "time_s,speed_mps\n";
  for (int t = 0; t <= 600; ++t) csv += std::to_string(t) + "," + std::to_string(v_mps) + "\n";
  return dir.Write("steady.csv", csv);
}

// The gear whose engine speed at v is nearest `rpm`.
int GearNear(const World& w, double v, double rpm) {
  int best = 1;
  for (int g = 1; g <= w.num_gears(); ++g) {
    if (std::abs(v * w.rpm_per_mps(g) - rpm) < std::abs(v * w.rpm_per_mps(best) - rpm)) best = g;
  }
  return best;
}

VehicleSpec Spec(double mass_kg = 9070.0) {
  VehicleSpec s;
  s.mass_kg = mass_kg;
  return s;
}

TEST(AmtTest, AShiftOpensTheClutchForTheInterruptionAndThenDrivesAgain) {
  TempDir dir;
  auto w = MakeWorld(SteadyCycle(dir, 12.0), AmtConfig());
  Fleet fleet(w, {Spec()}, false);
  const int g0 = GearNear(*w, 12.0, 1700.0);
  fleet.SetState(0, 12.0, g0, 38.0);
  StepOutputs out;
  const int steps = static_cast<int>(std::lround(1.0 / w->config().dt_s));  // 1 s at 0.2 s
  double torque = 8000.0;
  int up = 1;
  fleet.Step(&torque, &up, &out);
  EXPECT_EQ(fleet.gear(0), g0 + 1);
  EXPECT_EQ(out.applied_gear_change[0], 1);
  for (int k = 0; k < steps; ++k) {
    if (k > 0) {
      int none = 0;
      fleet.Step(&torque, &none, &out);
    }
    EXPECT_TRUE(out.interrupted[0]) << k;
    EXPECT_EQ(out.applied_torque_nm[0], 0.0) << k;  // no engine torque reaches the wheels
    EXPECT_LT(fleet.accel_mps2(0), 0.0) << k;       // the truck coasts on its road load
    EXPECT_EQ(out.engine_torque_nm[0], 0.0) << k;   // an upshift: the engine at zero torque
    EXPECT_GT(out.fuel_rate_g_per_s[0], 0.0) << k;
  }
  int none = 0;
  fleet.Step(&torque, &none, &out);
  EXPECT_FALSE(out.interrupted[0]);
  EXPECT_GT(out.applied_torque_nm[0], 0.0);
}

TEST(AmtTest, TheServiceBrakesWorkDuringAShift) {
  TempDir dir;
  auto w = MakeWorld(SteadyCycle(dir, 12.0), AmtConfig());
  Fleet fleet(w, {Spec()}, false);
  fleet.SetState(0, 12.0, GearNear(*w, 12.0, 1500.0), 38.0);
  StepOutputs out;
  double torque = -6000.0;
  int down = -1;
  fleet.Step(&torque, &down, &out);
  ASSERT_TRUE(out.interrupted[0]);
  EXPECT_NEAR(out.brake_torque_nm[0], -6000.0, 1e-9);
  EXPECT_NEAR(out.applied_torque_nm[0], -6000.0, 1e-9);
}

TEST(AmtTest, ADownshiftRevsTheEngineUpAndBurnsMoreThanAnUpshift) {
  TempDir dir;
  auto w = MakeWorld(SteadyCycle(dir, 12.0), AmtConfig());
  const int g0 = GearNear(*w, 12.0, 1400.0);
  double fuel[2];
  int k = 0;
  for (int u : {1, -1}) {
    Fleet fleet(w, {Spec()}, false);
    fleet.SetState(0, 12.0, g0, 38.0);
    StepOutputs out;
    double torque = 0.0;
    fleet.Step(&torque, &u, &out);
    ASSERT_TRUE(out.interrupted[0]);
    if (u < 0) {
      // J * d(omega) / t_interruption, fuelled from the map.
      const double from = 12.0 * w->rpm_per_mps(g0), to = 12.0 * w->rpm_per_mps(g0 - 1);
      EXPECT_NEAR(out.engine_torque_nm[0], 1.2 * (to - from) * M_PI / 30.0 / 1.0, 1e-9);
    }
    fuel[k++] = out.fuel_rate_g_per_s[0];
  }
  EXPECT_GT(fuel[1], fuel[0]);
}

TEST(AmtTest, TheTcuTimersHoldShiftsBack) {
  TempDir dir;
  auto w = MakeWorld(SteadyCycle(dir, 14.0), AmtConfig());
  const int g0 = GearNear(*w, 14.0, 1600.0);
  Fleet fleet(w, {Spec()}, false);
  fleet.SetState(0, 14.0, g0, 44.0);
  StepOutputs out;
  double torque = 3000.0;
  const double dt = w->config().dt_s;
  int up = 1;
  fleet.Step(&torque, &up, &out);
  ASSERT_EQ(fleet.gear(0), g0 + 1);
  int since = 0;  // steps since the upshift started
  // No shift while one is under way or within 2 s; no downshift within 6 s of an upshift.
  std::vector<int> applied;
  for (int k = 1; k <= 40; ++k) {
    int down = -1;
    const int g0 = fleet.gear(0);
    fleet.Step(&torque, &down, &out);
    ++since;
    if (fleet.gear(0) != g0) {
      applied.push_back(k);
      break;
    }
    // ShiftAllowed speaks of the next step, (since + 1) steps after the upshift started.
    EXPECT_FALSE(fleet.ShiftAllowed(0, -1) && (since + 1) * dt + 1e-9 < 6.0);
  }
  ASSERT_EQ(applied.size(), 1u);
  EXPECT_NEAR(applied[0] * dt, 6.0, 1e-9);  // the first step the downshift was allowed

  // Another upshift right after: held until 2 s.
  Fleet f2(w, {Spec()}, false);
  f2.SetState(0, 14.0, g0 - 1, 44.0);
  f2.Step(&torque, &up, &out);
  int k = 0;
  while (f2.gear(0) == g0 && k < 40) {
    int again = 1;
    f2.Step(&torque, &again, &out);
    ++k;
  }
  EXPECT_EQ(f2.gear(0), g0 + 1);
  EXPECT_NEAR(k * dt, 2.0, 1e-9);
}

TEST(AmtTest, TheFullLoadBuildsUpAsAFirstOrderLag) {
  TempDir dir;
  const double v = 12.0;
  auto w = MakeWorld(SteadyCycle(dir, v), AmtConfig());
  Fleet fleet(w, {Spec()}, false);
  // Low engine speed (below 1,600 rpm): tau = 0.6 s. From zero torque, ask for far more than
  // the full load.
  const int gear = GearNear(*w, v, 1250.0);
  ASSERT_LT(v * w->rpm_per_mps(gear), 1500.0);
  fleet.SetState(0, v, gear, 200.0);
  StepOutputs out;
  const double dt = w->config().dt_s;
  const double gain = 1.0 - std::exp(-dt / 0.6);
  double prev = 0.0;
  for (int k = 0; k < 6; ++k) {
    double torque = 1e6;
    int none = 0;
    const double rpm = fleet.speed_mps(0) * w->rpm_per_mps(gear);
    const double full = w->engine().MaxTorqueNm(rpm);
    fleet.Step(&torque, &none, &out);
    const double expected = prev + (full - prev) * gain;
    EXPECT_NEAR(out.engine_torque_nm[0], expected, 1e-6) << k;
    EXPECT_LT(out.engine_torque_nm[0], full) << k;
    prev = out.engine_torque_nm[0];
  }
  // At high engine speed the lag is shorter (tau 0.25 s).
  EXPECT_NEAR(w->TorqueBuildupGain(2100.0), 1.0 - std::exp(-dt / 0.25), 1e-12);
  EXPECT_NEAR(w->TorqueBuildupGain(1500.0), gain, 1e-12);
  EXPECT_NEAR(w->TorqueBuildupGain(1800.0), 1.0 - std::exp(-dt / 0.425), 1e-3);
}

TEST(AmtTest, TheIdealModelShiftsAtOnce) {
  TempDir dir;
  auto w = MakeWorld(SteadyCycle(dir, 12.0), PaperSimConfig());
  Fleet fleet(w, {Spec()}, false);
  const int g0 = GearNear(*w, 12.0, 1600.0);
  fleet.SetState(0, 12.0, g0, 38.0);
  StepOutputs out;
  double torque = 5000.0;
  int up = 1;
  fleet.Step(&torque, &up, &out);
  EXPECT_FALSE(out.interrupted[0]);
  EXPECT_GT(out.applied_torque_nm[0], 0.0);
  int down = -1;
  fleet.Step(&torque, &down, &out);  // no timers
  EXPECT_EQ(fleet.gear(0), g0);
}

// The nominal-model source does not know the payload or the grade; its observer finds them
// and the truck tracks A_des again within a few seconds.
TEST(AmtTest, TheNominalSourceClosesTheLoopOnTheMeasuredAcceleration) {
  TempDir dir;
  SimConfig c = AmtConfig();
  c.grade_profile = dir.Write("grade.csv", "position_m,grade_pct\n0,3\n100000,3\n");
  const std::string cycle = SteadyCycle(dir, 15.0);
  auto w = MakeWorld(cycle, c);
  const int gear = GearNear(*w, 15.0, 1700.0);
  Fleet fleet(w, {Spec(14000.0)}, false);
  fleet.SetState(0, 15.0, gear, 47.0);
  StepOutputs out;
  double first_error = 0.0, late_error = 0.0;
  for (int k = 0; k < 100; ++k) {
    double torque;
    int gear_change;
    fleet.SourceActions(&torque, &gear_change);
    gear_change = 0;  // hold the gear: this is about the torque loop
    const double a_des = fleet.desired_accel_mps2(0);
    fleet.Step(&torque, &gear_change, &out);
    const double err = std::abs(a_des - fleet.accel_mps2(0));
    if (k == 0) first_error = err;
    if (k >= 50) late_error = std::max(late_error, err);
  }
  EXPECT_GT(first_error, 0.2);  // 5 t and 3 % that the nominal model does not know
  EXPECT_LT(late_error, 0.05);

  // The paper's ideal inversion tracks from the first step.
  SimConfig t = c;
  t.source_policy.model = "true";
  t.engine.torque_buildup_slow_s = t.engine.torque_buildup_fast_s = 0.0;
  auto wt = MakeWorld(cycle, t);
  Fleet ideal(wt, {Spec(14000.0)}, false);
  ideal.SetState(0, 15.0, gear, 47.0);
  double torque;
  int gear_change;
  ideal.SourceActions(&torque, &gear_change);
  gear_change = 0;
  const double a_des = ideal.desired_accel_mps2(0);
  ideal.Step(&torque, &gear_change, &out);
  EXPECT_NEAR(ideal.accel_mps2(0), a_des, 1e-6);
}

TEST(AmtTest, RadarInputsAreTheGapClosingSpeedAndHeadway) {
  auto w = MakeWorld("hwfet", AmtConfig());
  Fleet fleet(w, {Spec()}, false);
  fleet.SetState(0, 20.0, 9, 50.0);
  EXPECT_NEAR(fleet.gap_m(0), 50.0, 1e-12);
  EXPECT_NEAR(fleet.closing_speed_mps(0), 20.0 - fleet.lead_speed_mps(0), 1e-12);
  EXPECT_NEAR(fleet.time_headway_s(0), 2.5, 1e-12);
  fleet.SetState(0, 2.0, 2, 50.0);
  EXPECT_EQ(fleet.time_headway_s(0), Fleet::kMaxHeadwayS);  // capped
  // The IDM's desired gap at equal speeds: s0 + v*T.
  fleet.SetState(0, 10.0, 6, 50.0);
  EXPECT_NEAR(fleet.desired_gap_m(0), 2.0 + 10.0 * 3.0, 1e-9);
}

// At rest with the driver not moving off, the source holds the truck: it idles.
TEST(AmtTest, AStoppedTruckIdles) {
  for (const SimConfig& c : {AmtConfig(), PaperSimConfig()}) {
    auto w = MakeWorld("hwfet", c);
    Fleet fleet(w, {Spec()}, false);
    StepOutputs out;
    double torque;
    int gear_change;
    fleet.SetState(0, 0.0, 1, 2.0);  // lead stopped 2 m ahead
    ASSERT_LE(fleet.desired_accel_mps2(0), 0.0);
    fleet.SourceActions(&torque, &gear_change);
    EXPECT_LE(torque, 0.0);
    fleet.Step(&torque, &gear_change, &out);
    EXPECT_NEAR(out.fuel_rate_g_per_s[0], w->engine().IdleFuelGPerS(), 1e-12);
    EXPECT_EQ(fleet.speed_mps(0), 0.0);
  }
}

TEST(AmtTest, HardBrakingByTheDriverIsAFloorForAnyPolicy) {
  auto w = MakeWorld("hwfet", AmtConfig());
  Fleet fleet(w, {Spec()}, false);
  fleet.SetState(0, 20.0, 9, 12.0);  // 12 m behind a lead at 20 m/s: the driver brakes hard
  ASSERT_LT(fleet.desired_accel_mps2(0), w->config().safety.brake_threshold_mps2);
  const double source = fleet.SourceTorque(0, 9);
  ASSERT_LT(source, 0.0);
  StepOutputs out;
  double coast = 0.0;  // a residual that removes the braking
  int none = 0;
  fleet.Step(&coast, &none, &out);
  EXPECT_NEAR(out.applied_torque_nm[0], source, 1e-6);
  // More braking than the source's is kept.
  Fleet f2(w, {Spec()}, false);
  f2.SetState(0, 20.0, 9, 12.0);
  double harder = 2.0 * source;
  f2.Step(&harder, &none, &out);
  EXPECT_NEAR(out.applied_torque_nm[0], harder, 1e-6);
}

TEST(AmtTest, ACollisionEndsTheRunAsFailed) {
  SimConfig c = AmtConfig();
  c.safety.arbitration = false;
  auto w = MakeWorld("hwfet", c);
  Fleet fleet(w, {Spec()}, false);
  fleet.SetState(0, 25.0, 10, 10.0);
  StepOutputs out;
  int steps = 0;
  while (!fleet.all_finished() && steps < 1000) {
    double torque = 3000.0;  // never brakes
    int none = 0;
    fleet.Step(&torque, &none, &out);
    ++steps;
  }
  ASSERT_TRUE(fleet.all_finished());
  EXPECT_LT(steps, 100);
  EXPECT_EQ(out.done[0], 1);
  auto runs = fleet.TakeFinished();
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_TRUE(runs[0].second.collided);
  EXPECT_EQ(runs[0].second.term_sum[kCollisionTerm], 1.0);
  EXPECT_LT(out.reward[0], -c.reward.w_collision + 1e-9);
}

// Falling back beyond the corridor counts when the policy asks for less than the source, not
// when the truck cannot keep up.
TEST(AmtTest, TheCorridorCountsWhatThePolicyLetsTheGapDo) {
  EvalOptions o;
  o.cycle = "ftp75+hudds";
  o.runs = 4;
  o.noise = true;
  auto base = RunEvaluation(SimConfig(), o);
  o.policy = BuiltinPolicy::kLag;
  auto lag = RunEvaluation(SimConfig(), o);
  ASSERT_TRUE(base.ok() && lag.ok());
  EXPECT_EQ(base->corridor_violation_s, 0.0);
  EXPECT_GT(lag->corridor_violation_s, 100.0);
  EXPECT_GT(lag->max_headway_s, 2.0 * base->max_headway_s);
  EXPECT_GT(lag->term_means[kCorridorTerm], 0.0);
}

}  // namespace
}  // namespace rpl::fleet_sim
