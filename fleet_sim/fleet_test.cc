// The batched environment: per-vehicle state, determinism, noise, reward, auto-reset.
#include "fleet_sim/fleet.h"

#include <cmath>

#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

std::vector<EpisodeMetrics> RunToEnd(Fleet& fleet) {
  std::vector<EpisodeMetrics> runs(fleet.size());
  std::vector<double> torque(fleet.size());
  std::vector<int> gear(fleet.size());
  StepOutputs out;
  while (!fleet.all_finished()) {
    fleet.SourceActions(torque.data(), gear.data());
    fleet.Step(torque.data(), gear.data(), &out);
    for (auto& [i, m] : fleet.TakeFinished()) runs[i] = m;
  }
  return runs;
}

TEST(FleetTest, BatchedTrucksMatchTrucksSteppedAlone) {
  SimConfig c = PaperSimConfig();
  c.fleet.mass_kg = {8000, 13000};
  c.fleet.rolling_resistance = {0.006, 0.012};
  auto w = MakeWorld("artemis_urban+hudds", c);
  std::vector<VehicleSpec> specs = MakeFleetSpecs(c, 3, 1, 42, true);
  Fleet batch(w, specs, false);
  std::vector<EpisodeMetrics> together = RunToEnd(batch);
  for (int i = 0; i < 3; ++i) {
    Fleet alone(w, {specs[i]}, false);
    EpisodeMetrics m = RunToEnd(alone)[0];
    EXPECT_EQ(m.fuel_g, together[i].fuel_g) << i;
    EXPECT_EQ(m.distance_m, together[i].distance_m) << i;
    EXPECT_EQ(m.shifts, together[i].shifts) << i;
  }
  EXPECT_NE(together[0].fuel_g, together[1].fuel_g);
}

TEST(FleetTest, VehicleParametersAreDrawnWithinTheConfiguredRanges) {
  SimConfig c = PaperSimConfig();
  c.fleet.mass_kg = {8000, 13000};
  c.fleet.drag_coefficient = {0.6, 0.7};
  std::vector<VehicleSpec> specs = MakeFleetSpecs(c, 64, 3, 5, true);
  std::vector<VehicleSpec> again = MakeFleetSpecs(c, 64, 3, 5, true);
  double lo = 1e9, hi = 0;
  for (int i = 0; i < 64; ++i) {
    EXPECT_GE(specs[i].mass_kg, 8000);
    EXPECT_LE(specs[i].mass_kg, 13000);
    EXPECT_GE(specs[i].drag_coefficient, 0.6);
    EXPECT_LE(specs[i].drag_coefficient, 0.7);
    EXPECT_EQ(specs[i].rolling_resistance, 0.015);
    EXPECT_EQ(specs[i].cycle, i % 3);
    EXPECT_EQ(specs[i].mass_kg, again[i].mass_kg);
    lo = std::min(lo, specs[i].mass_kg);
    hi = std::max(hi, specs[i].mass_kg);
  }
  EXPECT_GT(hi - lo, 2500);
}

TEST(FleetTest, HeavierTrucksBurnMoreFuel) {
  SimConfig c = PaperSimConfig();
  auto w = MakeWorld("hudds", c);
  VehicleSpec light, heavy;
  heavy.mass_kg = 14000;
  Fleet fleet(w, {light, heavy}, false);
  std::vector<EpisodeMetrics> m = RunToEnd(fleet);
  EXPECT_GT(m[1].fuel_g, m[0].fuel_g * 1.1);
}

TEST(FleetTest, SameSeedSameRunOtherSeedOtherRun) {
  auto w = MakeWorld("ftp75");
  VehicleSpec a;
  a.noise = true;
  a.seed = 9;
  VehicleSpec b = a;
  b.seed = 10;
  Fleet f1(w, {a, a, b}, false);
  std::vector<EpisodeMetrics> m = RunToEnd(f1);
  EXPECT_EQ(m[0].fuel_g, m[1].fuel_g);
  EXPECT_NE(m[0].fuel_g, m[2].fuel_g);
}

TEST(FleetTest, LeadNoiseIsOneOffsetPerWindowWithinTheAmplitude) {
  SimConfig c = PaperSimConfig();
  auto w = MakeWorld("hwfet", c);
  VehicleSpec s;
  s.noise = true;
  s.seed = 3;
  Fleet fleet(w, {s}, false);
  const DriveCycle& cycle = w->cycles()[0];
  const double amp = c.lead.noise_amplitude_mps;
  std::vector<double> offsets_in_window;
  StepOutputs out;
  double torque;
  int gear;
  int64_t window = 0;
  std::vector<double> window_offsets;
  while (!fleet.all_finished() && fleet.time_s(0) < 700) {
    fleet.SourceActions(&torque, &gear);
    fleet.Step(&torque, &gear, &out);
    double t = fleet.time_s(0);
    double base = cycle.SpeedAt(t);
    if (base <= amp) continue;  // offset clipped or not applied
    double offset = fleet.lead_speed_mps(0) - base;
    ASSERT_LE(std::abs(offset), amp + 1e-12);
    int64_t k = static_cast<int64_t>(t / 60.0);
    if (k != window) {
      window = k;
      window_offsets.push_back(offset);
      offsets_in_window.clear();
    }
    if (!offsets_in_window.empty()) {
      ASSERT_NEAR(offset, offsets_in_window.front(), 1e-9) << t;
    }
    offsets_in_window.push_back(offset);
  }
  ASSERT_GE(window_offsets.size(), 5u);
  EXPECT_NE(window_offsets[1], window_offsets[2]);
}

TEST(FleetTest, NoNoiseMeansTheLeadDrivesTheCycleExactly) {
  auto w = MakeWorld("udds");
  Fleet fleet(w, {VehicleSpec()}, false);
  StepOutputs out;
  double torque;
  int gear;
  while (!fleet.all_finished()) {
    fleet.SourceActions(&torque, &gear);
    fleet.Step(&torque, &gear, &out);
    ASSERT_EQ(fleet.lead_speed_mps(0), w->cycles()[0].SpeedAt(fleet.time_s(0)));
  }
  // The lead's integrated distance equals the trace's trapezoidal distance.
  double lead_distance = fleet.gap_m(0) + fleet.position_m(0) - w->config().driver.min_gap_m;
  EXPECT_NEAR(lead_distance, w->cycles()[0].DistanceM(), 1e-6 * w->cycles()[0].DistanceM());
}

TEST(FleetTest, RewardIsTheWeightedSumOfNormalisedTerms) {
  SimConfig c = PaperSimConfig();
  auto w = MakeWorld("ftp75", c);
  Fleet fleet(w, MakeFleetSpecs(c, 4, 1, 1, true), false);
  std::vector<double> torque(4);
  std::vector<int> gear(4);
  StepOutputs out;
  int shifts_seen = 0;
  for (int k = 0; k < 3000; ++k) {
    fleet.SourceActions(torque.data(), gear.data());
    // Perturb: a learner's action need not be the source's.
    for (int i = 0; i < 4; ++i) torque[i] *= 1.0 + 0.3 * std::sin(0.1 * k + i);
    fleet.Step(torque.data(), gear.data(), &out);
    for (int i = 0; i < 4; ++i) {
      double sum = 0;
      const double weights[] = {c.reward.w_accel, c.reward.w_torque, c.reward.w_fuel,
                                c.reward.w_gear, c.reward.w_power_reserve};
      for (int q = 0; q < kNumRewardTerms; ++q) {
        ASSERT_GE(out.terms[q][i], 0.0);
        ASSERT_LE(out.terms[q][i], 1.0);
        sum += weights[q] * out.terms[q][i];
      }
      ASSERT_NEAR(out.reward[i], -sum, 1e-12);
      ASSERT_EQ(out.terms[kGearTerm][i], std::abs(out.applied_gear_change[i]));
      shifts_seen += out.applied_gear_change[i] != 0;
    }
  }
  EXPECT_GT(shifts_seen, 10);
}

TEST(FleetTest, StepReportsTheSaturatedActions) {
  auto w = MakeWorld("ftp75");
  Fleet fleet(w, {VehicleSpec()}, false);
  StepOutputs out;
  double torque = 1e9;
  int gear_change = 1;  // at rest only first gear is feasible
  fleet.Step(&torque, &gear_change, &out);
  EXPECT_EQ(out.applied_gear_change[0], 0);
  EXPECT_EQ(fleet.gear(0), 1);
  EXPECT_NEAR(out.applied_torque_nm[0], w->engine().MaxTorqueNm(700) * w->drive_factor(1), 1e-6);
  EXPECT_LT(out.applied_torque_nm[0], torque);
}

TEST(FleetTest, AutoResetStartsTheNextRun) {
  auto w = MakeWorld("us06");
  VehicleSpec s;
  s.noise = true;
  Fleet fleet(w, {s, s}, true);
  std::vector<double> torque(2);
  std::vector<int> gear(2);
  StepOutputs out;
  int finished = 0;
  for (int k = 0; k < 2 * 3200; ++k) {
    fleet.SourceActions(torque.data(), gear.data());
    fleet.Step(torque.data(), gear.data(), &out);
    for (auto& [i, m] : fleet.TakeFinished()) {
      ++finished;
      EXPECT_GT(m.mpg, 3.0);
      EXPECT_GE(m.travel_time_s, 600.0);
    }
  }
  EXPECT_GE(finished, 4);
  EXPECT_FALSE(fleet.all_finished());
}

}  // namespace
}  // namespace rpl::fleet_sim
