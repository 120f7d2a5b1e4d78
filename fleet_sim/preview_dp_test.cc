#include "fleet_sim/preview_dp.h"

#include <cmath>
#include <cstdio>
#include <functional>

#include "fleet_sim/powertrain.h"
#include "fleet_sim/test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

using ::testing::HasSubstr;

// A short urban trip: launch to 12 m/s, cruise, slow to 6 m/s, stop, launch to 9 m/s, stop.
DriveCycle ShortCycle() {
  std::vector<double> v;
  auto ramp = [&](double to, int seconds) {
    const double from = v.empty() ? 0.0 : v.back();
    for (int s = 1; s <= seconds; ++s) v.push_back(from + (to - from) * s / seconds);
  };
  v.push_back(0.0);
  ramp(0.0, 3);
  ramp(12.0, 14);
  ramp(12.0, 20);
  ramp(6.0, 6);
  ramp(6.0, 10);
  ramp(0.0, 6);
  ramp(0.0, 8);
  ramp(9.0, 10);
  ramp(9.0, 8);
  ramp(0.0, 8);
  ramp(0.0, 5);
  return DriveCycle("short", 1.0, v);
}

std::shared_ptr<const World> ShortWorld() {
  auto w = World::Create(SimConfig(), {ShortCycle()});
  EXPECT_TRUE(w.ok()) << w.status();
  return *w;
}

VehicleSpec Spec(bool noise, uint64_t seed) {
  VehicleSpec s;
  s.noise = noise;
  s.seed = seed;
  return s;
}

// One run of `policy` (torque and gear change for the fleet's truck 0), recorded as
// RecordBaselineRuns does.
BaselineRun RecordRun(std::shared_ptr<const World> world, const VehicleSpec& spec,
                      const std::function<void(const Fleet&, double*, int*)>& policy) {
  Fleet fleet(world, {spec}, /*auto_reset=*/false);
  BaselineRun r;
  r.params = fleet.params(0);
  auto record = [&] {
    r.lead_pos_m.push_back(fleet.position_m(0) + fleet.gap_m(0));
    r.lead_speed_mps.push_back(fleet.lead_speed_mps(0));
    r.ego_pos_m.push_back(fleet.position_m(0));
    r.ego_speed_mps.push_back(fleet.speed_mps(0));
  };
  record();
  StepOutputs out;
  while (!fleet.finished(0)) {
    double torque;
    int gear_change;
    policy(fleet, &torque, &gear_change);
    fleet.Step(&torque, &gear_change, &out);
    record();
    for (auto& [i, m] : fleet.TakeFinished()) r.metrics = m;
  }
  return r;
}

// The source policy, but it coasts (no torque) whenever the driver asks for a gentle
// deceleration: a crude "anticipating" probe.
void CoastingProbe(const Fleet& fleet, double* torque, int* gear_change) {
  fleet.SourceActions(torque, gear_change);
  const double a = fleet.desired_accel_mps2(0);
  if (a < 0.0 && a > -0.6) *torque = 0.0;
}

TEST(PreviewDpTest, BoundIsAtLeastTheBaselineWithAndWithoutNoise) {
  auto world = ShortWorld();
  const auto runs = RecordBaselineRuns(world, {Spec(false, 1), Spec(true, 7), Spec(true, 8)});
  for (const BaselineRun& run : runs) {
    auto r = SolvePreviewDp(MakePreviewDpInput(*world, run, CorridorOptions()), PreviewDpOptions());
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_GE(r->mpg, run.metrics.mpg);
    EXPECT_GT(r->distance_m, 0.0);
    EXPECT_NEAR(r->travel_time_s, run.metrics.travel_time_s, 1e-9);
  }
}

TEST(PreviewDpTest, BoundIsAtLeastACoastingProbe) {
  auto world = ShortWorld();
  const BaselineRun base = RecordBaselineRuns(world, {Spec(false, 1)})[0];
  const BaselineRun probe = RecordRun(world, Spec(false, 1), CoastingProbe);
  ASSERT_FALSE(probe.metrics.collided);
  ASSERT_EQ(probe.lead_pos_m.size(), probe.ego_pos_m.size());
  // The probe drives its own trajectory: the corridor is the one around it.
  PreviewDpInput in = MakePreviewDpInput(*world, probe, CorridorOptions());
  auto r = SolvePreviewDp(in, PreviewDpOptions());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GE(r->mpg, probe.metrics.mpg);
  EXPECT_GE(r->mpg, base.metrics.mpg);
}

TEST(PreviewDpTest, TrajectoryStaysInTheCorridorWithinTheTruckLimits) {
  auto world = ShortWorld();
  const World& w = *world;
  const BaselineRun run = RecordBaselineRuns(world, {Spec(true, 3)})[0];
  const PreviewDpInput in = MakePreviewDpInput(w, run, CorridorOptions());
  PreviewDpOptions opt;
  auto r = SolvePreviewDp(in, opt);
  ASSERT_TRUE(r.ok()) << r.status();
  const size_t k_end = in.lead_pos_m.size();
  ASSERT_EQ(r->speed_mps.size(), k_end);
  ASSERT_EQ(r->position_m.size(), k_end);
  EXPECT_EQ(r->speed_mps.front(), 0.0);
  EXPECT_EQ(r->position_m.front(), 0.0);
  EXPECT_NEAR(r->speed_mps.back(), 0.0, 1e-12);
  EXPECT_NEAR(r->position_m.back(), r->distance_m, 1e-6);
  const int m = static_cast<int>(std::lround(opt.stage_s / in.dt_s));
  const double dx = r->position_step_m;
  const double v_cap = w.max_road_speed_mps() + opt.speed_step_mps;
  for (size_t k = 0; k < k_end; ++k) {
    ASSERT_GE(r->speed_mps[k], -1e-12) << k;
    ASSERT_LE(r->speed_mps[k], v_cap) << k;
    if (k + 1 < k_end) {
      ASSERT_NEAR(r->position_m[k + 1] - r->position_m[k],
                  0.5 * (r->speed_mps[k] + r->speed_mps[k + 1]) * in.dt_s, 1e-9)
          << k;
    }
    const double gap = in.lead_pos_m[k] - r->position_m[k];
    if (k % m == 0 || k + 1 == k_end) {
      // At stage boundaries: inside the corridor widened by one position step.
      ASSERT_GE(gap, in.gap_lo_m[k] - dx - 1e-9) << k;
      ASSERT_LE(gap, in.gap_hi_m[k] + dx + 1e-9) << k;
    }
    ASSERT_GT(gap, 0.0) << k;
  }
  // Every stage's acceleration is one some feasible gear delivers at the stage's mean speed
  // (full load up, engine braking and service brakes down).
  for (size_t k0 = 0; k0 + 1 < k_end; k0 += m) {
    const size_t k1 = std::min(k0 + m, k_end - 1);
    const double v0 = r->speed_mps[k0], v1 = r->speed_mps[k1];
    const double v = 0.5 * (v0 + v1);
    if (v == 0.0) continue;
    const double a = (v1 - v0) / ((k1 - k0) * in.dt_s);
    double sin_psi, cos_psi;
    w.road().At(0.5 * (r->position_m[k0] + r->position_m[k1]), &sin_psi, &cos_psi);
    const double load = RoadLoadN(in.params, v, sin_psi, cos_psi);
    bool deliverable = false;
    for (int g = 1; g <= w.num_gears(); ++g) {
      if (!w.GearFeasible(g, v)) continue;
      const double need = InverseDynamicsTorqueNm(w, in.params, g, v, a, load);
      const double hi = ApplyTorque(w, g, v, 1e12).wheel_torque_nm;
      const double lo = ApplyTorque(w, g, v, -1e12).wheel_torque_nm;
      deliverable |= need <= hi + 1e-6 && need >= lo - 1e-6;
    }
    EXPECT_TRUE(deliverable) << "stage from step " << k0 << ": a " << a << " at " << v;
  }
}

TEST(PreviewDpTest, AFinerGridChangesTheBoundLittle) {
  auto world = ShortWorld();
  const BaselineRun run = RecordBaselineRuns(world, {Spec(false, 1)})[0];
  auto e = MeasurePreviewDpGridError(MakePreviewDpInput(*world, run, CorridorOptions()),
                                     PreviewDpOptions());
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_GT(e->mpg, 0.0);
  // Half the speed and position steps move the bound by well under 1 %.
  EXPECT_LT(std::abs(e->rel_diff), 0.01) << e->mpg << " vs " << e->mpg_fine;
}

TEST(PreviewDpTest, AStandingLeadLeavesTheTruckIdling) {
  auto world = ShortWorld();
  PreviewDpInput in;
  in.world = world.get();
  in.params = world->nominal_params();
  in.road = &world->road();
  in.dt_s = 0.2;
  const int k_end = 301;  // 60 s
  in.lead_pos_m.assign(k_end, 2.0);
  in.gap_lo_m.assign(k_end, 1.0);
  in.gap_hi_m.assign(k_end, 40.0);
  auto r = SolvePreviewDp(in, PreviewDpOptions());
  ASSERT_TRUE(r.ok()) << r.status();
  const double idle_g = ApplyTorque(*world, 1, 0.0, 0.0).fuel_rate_g_per_s * 60.0;
  EXPECT_NEAR(r->fuel_g, idle_g, 0.01 * idle_g);
  EXPECT_GE(r->fuel_g, idle_g - 1e-3);
  EXPECT_LT(r->distance_m, 1.5);
  EXPECT_NEAR(r->travel_time_s, 60.0, 1e-9);
}

TEST(PreviewDpTest, BadInputIsAnInvalidArgumentNamingTheField) {
  auto world = ShortWorld();
  PreviewDpInput good;
  good.world = world.get();
  good.params = world->nominal_params();
  good.road = &world->road();
  good.lead_pos_m = {2.0, 2.0, 2.0};
  good.gap_lo_m = {1.0, 1.0, 1.0};
  good.gap_hi_m = {40.0, 40.0, 40.0};
  ASSERT_TRUE(good.Validate().ok());
  auto expect_bad = [&](const PreviewDpInput& in, const PreviewDpOptions& opt,
                        const std::string& field) {
    auto r = SolvePreviewDp(in, opt);
    ASSERT_FALSE(r.ok()) << field;
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << r.status();
    EXPECT_THAT(std::string(r.status().message()), HasSubstr(field));
  };
  const PreviewDpOptions opt;
  PreviewDpInput in = good;
  in.world = nullptr;
  expect_bad(in, opt, "world");
  in = good;
  in.road = nullptr;
  expect_bad(in, opt, "road");
  in = good;
  in.lead_pos_m.clear();
  in.gap_lo_m.clear();
  in.gap_hi_m.clear();
  expect_bad(in, opt, "lead_pos_m");
  in = good;
  in.gap_lo_m.pop_back();
  expect_bad(in, opt, "gap_lo_m");
  in = good;
  in.gap_hi_m.push_back(40.0);
  expect_bad(in, opt, "gap_hi_m");
  in = good;
  in.gap_lo_m[1] = 50.0;
  expect_bad(in, opt, "gap_lo_m[1]");
  in = good;
  in.lead_pos_m[2] = std::nan("");
  expect_bad(in, opt, "lead_pos_m[2]");
  in = good;
  in.gap_hi_m[1] = std::numeric_limits<double>::infinity();
  expect_bad(in, opt, "gap_hi_m[1]");
  in = good;
  in.dt_s = 0.0;
  expect_bad(in, opt, "dt_s");
  in = good;
  in.params.mass_kg = -1.0;
  expect_bad(in, opt, "params.mass_kg");
  in = good;
  in.gap_lo_m[0] = 5.0;  // the start gap (2 m) is outside
  expect_bad(in, opt, "gap_lo_m[0]");
  PreviewDpOptions o = opt;
  o.stage_s = 0.3;  // not a multiple of 0.2 s
  expect_bad(good, o, "stage_s");
  o = opt;
  o.stage_s = std::nan("");
  expect_bad(good, o, "stage_s");
  o = opt;
  o.speed_step_mps = 0.0;
  expect_bad(good, o, "speed_step_mps");
  o = opt;
  o.speed_step_mps = 0.001;  // too many speeds
  expect_bad(good, o, "speed_step_mps");
  o = opt;
  o.grade_sin_step = -1.0;
  expect_bad(good, o, "grade_sin_step");
  o = opt;
  o.max_speed_mps = -3.0;
  expect_bad(good, o, "max_speed_mps");
}

TEST(PreviewDpTest, AnImpossibleCorridorIsAFailedPrecondition) {
  auto world = ShortWorld();
  PreviewDpInput in;
  in.world = world.get();
  in.params = world->nominal_params();
  in.road = &world->road();
  // The lead jumps 100 m ahead in 0.4 s and the gap must stay below 3 m.
  in.lead_pos_m = {2.0, 50.0, 102.0};
  in.gap_lo_m = {1.0, 1.0, 1.0};
  in.gap_hi_m = {3.0, 3.0, 3.0};
  auto r = SolvePreviewDp(in, PreviewDpOptions());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition) << r.status();
}

TEST(PreviewDpTest, RunsOnAGradedRoad) {
  TempDir dir;
  SimConfig config;
  config.grade_profile =
      dir.Write("grade.csv", "position_m,grade_pct\n0,0\n100,2\n250,-1.5\n400,0.5\n600,0\n");
  auto world = World::Create(config, {ShortCycle()});
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_FALSE((*world)->road().flat());
  const BaselineRun run = RecordBaselineRuns(*world, {Spec(false, 1)})[0];
  auto r = SolvePreviewDp(MakePreviewDpInput(**world, run, CorridorOptions()), PreviewDpOptions());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GE(r->mpg, run.metrics.mpg);
}

// The README's figures: rpl's cycles, noise-free, one run each, default and finer grid.
// Run with --gtest_also_run_disabled_tests --gtest_filter='*PrintFigures*'.
TEST(PreviewDpTest, DISABLED_PrintFigures) {
  for (const char* cycle : {"ftp75+hudds", "artemis_urban", "wltc3b_hd"}) {
    auto runs = PreviewDpForBaselineRuns(SimConfig(), cycle, 1, 1, false);
    ASSERT_TRUE(runs.ok()) << runs.status();
    const PreviewDpRun& r = (*runs)[0];
    auto world = MakeWorld(cycle);
    const BaselineRun base = RecordBaselineRuns(world, {VehicleSpec()})[0];
    auto e = MeasurePreviewDpGridError(MakePreviewDpInput(*world, base, CorridorOptions()),
                                       PreviewDpOptions());
    ASSERT_TRUE(e.ok()) << e.status();
    std::printf(
        "%s: baseline %.3f MPG (%.1f m, %.1f g); bound %.3f MPG (%.1f m, %.1f g, %.2f s, "
        "%lld states); finer grid %.3f MPG (%.2f s), rel diff %.4f %%\n",
        cycle, r.baseline.mpg, r.baseline.distance_m, r.baseline.fuel_g, r.bound.mpg,
        r.bound.distance_m, r.bound.fuel_g, r.bound.seconds, static_cast<long long>(r.bound.states),
        e->mpg_fine, e->seconds_fine, 100.0 * e->rel_diff);
  }
}

}  // namespace
}  // namespace rpl::fleet_sim
