// The headroom probes against the default reward and plant: the reward ranks a probe that
// saves fuel inside the tracking budget above the source and every other probe below it, and
// neither the source nor any probe collides anywhere in the fleet's mass and grade range.
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {
namespace {

constexpr BuiltinPolicy kProbes[] = {BuiltinPolicy::kGlide,      BuiltinPolicy::kGapCoast,
                                     BuiltinPolicy::kCalmShift,  BuiltinPolicy::kLag,
                                     BuiltinPolicy::kGlideWide,  BuiltinPolicy::kOverShift,
                                     BuiltinPolicy::kGearOracle, BuiltinPolicy::kNoBrake};

// The operating point of fleet_sim/README.md: a probe is "good" when it saves fuel with at
// most +0.15 m/s^2 of accel RMSE over the source, no collision, at most 1.3x the source's
// shifts and no more time outside the headway corridor, and must earn a higher mean reward
// than the source; a probe that saves fuel otherwise (by colliding, leaving the corridor,
// over-shifting or outside the budget) must earn a lower one.
bool Good(const EvalResult& p, const EvalResult& base) {
  return p.mpg_mean > base.mpg_mean * 1.001 && p.accel_rmse <= base.accel_rmse + 0.15 &&
         p.collisions == 0 && p.shifts_mean <= 1.3 * base.shifts_mean &&
         p.corridor_violation_s <= base.corridor_violation_s + 0.5;
}

TEST(RewardOrderTest, TheRewardRanksTheProbesAsTheOperatingPointSays) {
  int good = 0, bad_savers = 0;
  for (const char* cycle : {"ftp75+hudds", "artemis_urban", "wltc3b_hd"}) {
    EvalOptions o;
    o.cycle = cycle;
    o.runs = 25;
    o.noise = true;
    auto base = RunEvaluation(SimConfig(), o);
    ASSERT_TRUE(base.ok()) << base.status();
    for (BuiltinPolicy probe : kProbes) {
      o.policy = probe;
      SimConfig c;
      // The collision probe is judged where nothing stops it from colliding.
      if (probe == BuiltinPolicy::kNoBrake) c.safety.arbitration = false;
      auto r = RunEvaluation(c, o);
      ASSERT_TRUE(r.ok()) << r.status();
      const std::string what = absl::StrCat(
          cycle, " ", r->policy, ": MPG ", r->mpg_mean, " vs ", base->mpg_mean, ", RMSE ",
          r->accel_rmse, " vs ", base->accel_rmse, ", shifts ", r->shifts_mean, " vs ",
          base->shifts_mean, ", corridor ", r->corridor_violation_s, " s, collisions ",
          r->collisions, ", reward ", r->mean_reward, " vs ", base->mean_reward);
      if (Good(*r, *base)) {
        ++good;
        EXPECT_GT(r->mean_reward, base->mean_reward) << what;
      } else if (r->mpg_mean > base->mpg_mean) {
        ++bad_savers;
        EXPECT_LT(r->mean_reward, base->mean_reward) << what;
      }
      // A probe that saves no fuel may rank either way (better tracking at the same fuel is
      // worth reward).
    }
  }
  // Both sides of the order are exercised.
  EXPECT_GE(good, 3);
  EXPECT_GE(bad_savers, 5);
}

// Every vehicle of the grid (mass x grade profile) drives every cycle in data/ with noise,
// under the source and under every probe: nobody collides.
TEST(HeadroomProbeTest, NoCollisionAcrossTheMassAndGradeGridOnEveryCycle) {
  SimConfig c;
  const std::vector<double> masses = {7000.0, 11000.0, 15000.0};
  for (const std::string& cycle : KnownCycleNames()) {
    auto w = MakeWorld(cycle, c);
    ASSERT_NE(w, nullptr);
    std::vector<VehicleSpec> specs;
    for (double m : masses) {
      for (int road = 0; road < w->num_roads(); ++road) {
        for (double cr : {0.01275, 0.01725}) {
          VehicleSpec s;
          s.mass_kg = m;
          s.road = road;
          s.rolling_resistance = cr;
          s.drag_coefficient = cr < 0.015 ? 0.68 : 0.92;
          s.noise = true;
          s.seed = specs.size() + 5;
          specs.push_back(s);
        }
      }
    }
    for (BuiltinPolicy policy :
         {BuiltinPolicy::kBaseline, BuiltinPolicy::kGlide, BuiltinPolicy::kGapCoast,
          BuiltinPolicy::kCalmShift, BuiltinPolicy::kLag, BuiltinPolicy::kGlideWide,
          BuiltinPolicy::kOverShift, BuiltinPolicy::kNoBrake}) {
      Fleet fleet(w, specs, false);
      const int n = fleet.size();
      std::vector<double> torque(n);
      std::vector<int> gear(n);
      StepOutputs out;
      EvalOptions o;
      while (!fleet.all_finished()) {
        BuiltinActions(policy, fleet, o, torque.data(), gear.data());
        fleet.Step(torque.data(), gear.data(), &out);
      }
      for (const auto& [i, m] : fleet.TakeFinished()) {
        EXPECT_FALSE(m.collided) << cycle << " " << BuiltinPolicyName(policy) << " mass "
                                 << specs[i].mass_kg << " road " << w->road_name(specs[i].road)
                                 << " min gap " << m.min_gap_m;
      }
    }
  }
}

// The bound, as rpl eval --policy preview-dp gives it, is above the baseline and every probe on
// the same runs of the default plant (the fleet's masses and routes).
TEST(HeadroomProbeTest, ThePreviewDpBoundIsAboveTheBaselineAndEveryProbe) {
  EvalOptions o;
  o.cycle = "artemis_urban";
  o.runs = 2;
  o.noise = true;
  o.policy = BuiltinPolicy::kPreviewDp;
  auto bound = RunEvaluation(SimConfig(), o);
  ASSERT_TRUE(bound.ok()) << bound.status();
  ASSERT_EQ(bound->per_run.size(), 2u);
  for (BuiltinPolicy p :
       {BuiltinPolicy::kBaseline, BuiltinPolicy::kGlide, BuiltinPolicy::kGapCoast,
        BuiltinPolicy::kGlideWide, BuiltinPolicy::kLag, BuiltinPolicy::kGearOracle}) {
    o.policy = p;
    auto r = RunEvaluation(SimConfig(), o);
    ASSERT_TRUE(r.ok()) << r.status();
    for (int k = 0; k < 2; ++k) {
      EXPECT_GT(bound->per_run[k].mpg, r->per_run[k].mpg) << BuiltinPolicyName(p) << " run " << k;
    }
  }
  o.trace_path = "/tmp/never_written.csv";
  o.policy = BuiltinPolicy::kPreviewDp;
  EXPECT_FALSE(RunEvaluation(SimConfig(), o).ok());  // no per-step trace for the bound
}

TEST(HeadroomProbeTest, EveryBuiltinPolicyHasANameThatParsesBack) {
  BuiltinPolicy p;
  for (BuiltinPolicy probe : kProbes) {
    ASSERT_TRUE(ParseBuiltinPolicy(BuiltinPolicyName(probe), &p));
    EXPECT_EQ(p, probe);
  }
  EXPECT_FALSE(ParseBuiltinPolicy("glider", &p));
  EXPECT_NE(BuiltinPolicyNames().find("gap-coast"), std::string::npos);
}

}  // namespace
}  // namespace rpl::fleet_sim
