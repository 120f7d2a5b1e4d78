// Learning on the truck: the RPL agent with the settings of docs/results.md, a few training
// cycles of noisy FTP-75+HUDDS, fixed seed.
//
// What it checks is what this simulator allows (docs/results.md, "How much there is to gain"):
// the gear oracle bounds any gear policy's gain at +0.46 %, and torque rules gain 0.1 % at most, so
// the test asks for no negative transfer once the residual is on (every evaluation within
// 0.1 % of the baseline's MPG, acceleration tracking kept, the critic learning) and for the
// best evaluation to beat the baseline, by at least 0.005 % (the runs in docs/results.md are
// +0.016 % by cycle 20 and +0.046 % at their best, cycle 47). An agent that
// optimises the wrong objective fails it within these cycles (checked: the myopic gamma = 0
// agent on the reward weights this project started from fails it from cycle 4 on).
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "common/allocator.h"
#include "fleet_sim/eval.h"
#include "gtest/gtest.h"
#include "learner/train.h"

namespace rpl::learner {
namespace {

// docs/results.md's runs were made on the paper's plant (deploy/config/sim_paper.yaml).
TrainConfig ResultsSettings() {
  TrainConfig c;
  c.sim = fleet_sim::PaperSimConfig();
  c.agent = policy::AgentKind::kRpl;
  c.cycles = 20;
  c.batch_transitions = 1024;
  c.replay_max_sequences = 20000;
  c.final_eval_runs = 2;
  c.final_eval_cycles = {"ftp75+hudds"};
  c.checkpoint_every = 100;
  c.mpo.hidden_sizes = {128, 128};
  c.mpo.num_samples = 20;
  c.mpo.discount = 0.95;
  c.mpo.epsilon_mean = 0.001;
  c.mpo.initial_std = 0.011;
  // The paper's agent and gate on the paper's plant: the summed residual, the absolute test.
  c.mpo.policy.gear_head = policy::GearHead::kSummed;
  c.gate.test = GateTest::kAbsolute;
  c.gate.min_updates = 0;
  c.eval_runs = 1;
  c.seed = 1;
  return c;
}

TEST(LearningTest, RplOnTheTruckKeepsTheBaselineAndBeatsIt) {
  const std::string out =
      (std::filesystem::path(::testing::TempDir()) /
       ("learning_rpl_" + std::to_string(::getpid())))
          .string();
  std::filesystem::remove_all(out);
  TuneAllocatorForLargeBatches();
  const TrainConfig c = ResultsSettings();
  auto base = fleet_sim::RunEvaluation(c.sim, fleet_sim::EvalOptions());
  ASSERT_TRUE(base.ok()) << base.status();
  std::vector<CurveRow> rows;
  absl::Status s = RunTraining(c, out, false, [&](const CurveRow& r) { rows.push_back(r); });
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_EQ(rows.size(), 20u);
  int active = 0;
  double first_active_loss = -1.0, best_mpg = 0.0;
  for (const CurveRow& r : rows) {
    if (!r.residual_active) continue;
    ++active;
    if (first_active_loss < 0) first_active_loss = r.critic_loss;
    best_mpg = std::max(best_mpg, r.eval_mpg);
    EXPECT_GT(r.eval_mpg, base->mpg_mean * 0.999) << "cycle " << r.cycle;
    EXPECT_LT(r.eval_accel_rmse, 0.03) << "cycle " << r.cycle;
  }
  EXPECT_GE(active, 15) << "the critic-loss guard kept the residual off";
  EXPECT_GT(best_mpg, base->mpg_mean * 1.00005) << "baseline " << base->mpg_mean;
  std::filesystem::remove_all(out);
}

// The bias-free agent on the default plant (the settings of docs/results/default_rpl.yaml,
// smaller and shorter): once the gate opens the residual optimises its objective (the
// evaluation's mean reward passes the source's) and saves fuel, without a collision or a gear
// policy of its own.
TEST(LearningTest, BiasFreeRplOnTheDefaultPlantOptimisesItsRewardAndSavesFuel) {
  const std::string out = (std::filesystem::path(::testing::TempDir()) /
                           ("learning_default_" + std::to_string(::getpid())))
                              .string();
  std::filesystem::remove_all(out);
  TuneAllocatorForLargeBatches();
  TrainConfig c;
  c.agent = policy::AgentKind::kRpl;
  c.cycles = 12;
  c.updates_per_learn = 4;
  c.batch_transitions = 512;
  c.replay_max_sequences = 20000;
  c.train_vehicles = 4;
  c.eval_runs = 3;
  c.final_eval_runs = 1;
  c.final_eval_cycles = {"ftp75+hudds"};
  c.checkpoint_every = 100;
  c.mpo.hidden_sizes = {64, 64};
  c.mpo.num_samples = 16;
  c.mpo.epsilon_mean = 0.001;
  c.seed = 1;
  fleet_sim::EvalOptions eo;
  eo.runs = 3;
  eo.noise = false;
  auto base = fleet_sim::RunEvaluation(c.sim, eo);
  ASSERT_TRUE(base.ok()) << base.status();
  std::vector<CurveRow> rows;
  absl::Status s = RunTraining(c, out, false, [&](const CurveRow& r) { rows.push_back(r); });
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_EQ(rows.size(), 12u);
  double best_reward = -1e9, best_mpg = 0.0;
  for (const CurveRow& r : rows) {
    if (!r.residual_active) continue;
    best_reward = std::max(best_reward, r.eval_mean_reward);
    best_mpg = std::max(best_mpg, r.eval_mpg);
    EXPECT_EQ(r.eval_collisions, 0) << "cycle " << r.cycle;
    EXPECT_LT(r.eval_gear_off_source, 0.02) << "cycle " << r.cycle;
  }
  std::printf("baseline %.4f MPG, reward %.5f; best %.4f MPG, reward %.5f\n", base->mpg_mean,
              base->mean_reward, best_mpg, best_reward);
  EXPECT_TRUE(rows.back().residual_active);
  EXPECT_GT(best_reward, base->mean_reward) << "the learner did not optimise its objective";
  EXPECT_GT(best_mpg, base->mpg_mean * 1.003) << "baseline " << base->mpg_mean;
  std::filesystem::remove_all(out);
}

}  // namespace
}  // namespace rpl::learner
