// The training loop end to end on a short cycle with tiny networks: outputs, resume, errors.
#include "learner/train.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/agent_eval.h"
#include "replay/table.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;

TrainConfig Tiny(policy::AgentKind kind) {
  TrainConfig c;
  c.agent = kind;
  c.train_cycle = "artemis_urban";
  c.eval_cycle = "artemis_urban";
  c.cycles = 2;
  c.learn_every_steps = 250;
  c.batch_transitions = 60;
  c.min_replay_sequences = 10;
  c.checkpoint_every = 1;
  c.final_eval_runs = 2;
  c.final_eval_cycles = {"artemis_urban"};
  c.gate.critic_loss_threshold = 1e9;
  c.gate.min_updates = 0;  // switch the residual on at the first update
  c.mpo.hidden_sizes = {16};
  c.mpo.num_samples = 4;
  c.seed = 5;
  return c;
}

std::vector<std::string> Lines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  std::string l;
  while (std::getline(in, l)) lines.push_back(l);
  return lines;
}

std::string OutDir() {
  auto d =
      std::filesystem::path(::testing::TempDir()) /
      (std::string("train_") + ::testing::UnitTest::GetInstance()->current_test_info()->name() +
       "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  return d.string();
}

TEST(TrainTest, WritesCurvePolicyCheckpointAndTable2) {
  const std::string out = OutDir();
  int rows = 0;
  ASSERT_TRUE(RunTraining(Tiny(policy::AgentKind::kRpl), out, false, [&](const CurveRow& r) {
                ++rows;
                EXPECT_GT(r.eval_mpg, 3.0);
                EXPECT_GT(r.updates, 0);
                // Every reward is a price (<= 0) and a driving truck burns fuel:
                // a mean of 0 would be no steps summed.
                EXPECT_LT(r.train_mean_reward, 0.0);
                EXPECT_GT(r.train_mean_reward, -5.0);
              }).ok());
  EXPECT_EQ(rows, 2);
  std::vector<std::string> curve = Lines(out + "/curve.csv");
  ASSERT_EQ(curve.size(), 3u);
  EXPECT_EQ(curve[0], kCurveHeader);
  EXPECT_THAT(curve[2], ::testing::StartsWith("2,"));
  auto p = LoadAgentPolicy(out + "/policy.rplw");
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->kind, policy::AgentKind::kRpl);
  EXPECT_TRUE(p->residual_active);
  for (const char* f :
       {"/checkpoint/networks.rplw", "/checkpoint/learner_state.bin", "/checkpoint/replay.rplr",
        "/checkpoint/trainer_state.txt", "/table2.md", "/table2.json", "/best_policy.rplw"}) {
    EXPECT_TRUE(std::filesystem::exists(out + f)) << f;
  }
  std::vector<std::string> table = Lines(out + "/table2.md");
  ASSERT_EQ(table.size(), 5u);
  EXPECT_THAT(table[2], HasSubstr("| artemis_urban | baseline | 2 |"));
  EXPECT_THAT(table[3], HasSubstr("| rpl (final, cycle 2) | 2 |"));
  // The selected version is the cycle with the best evaluated MPG.
  int best_cycle = 0;
  double best_mpg = -1.0;
  for (size_t k = 1; k < curve.size(); ++k) {
    int cycle;
    long long updates;
    double mpg;
    ASSERT_EQ(std::sscanf(curve[k].c_str(), "%d,%lld,%lf", &cycle, &updates, &mpg), 3);
    if (mpg > best_mpg) best_mpg = mpg, best_cycle = cycle;
  }
  EXPECT_THAT(table[4], HasSubstr("| rpl (selected, cycle " + std::to_string(best_cycle) + ") |"));
}

// With a decision interval replay gets one transition per decision: a fifth of the rows, each
// with the interval's discount, and the policy file says how it decides.
TEST(TrainTest, ADecisionIntervalStoresOneTransitionPerDecision) {
  auto replay_of = [](int decision_steps, int64_t* sequences, std::vector<float>* discounts) {
    const std::string out = OutDir() + "_" + std::to_string(decision_steps);
    TrainConfig c = Tiny(policy::AgentKind::kRpl);
    c.cycles = 1;
    c.controller.decision_steps = decision_steps;
    ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
    auto p = LoadAgentPolicy(out + "/policy.rplw");
    ASSERT_TRUE(p.ok()) << p.status();
    EXPECT_EQ(p->controller.decision_steps, decision_steps);
    replay::TableOptions topt;
    const int width =
        policy::ObservationSize(policy::AgentKind::kRpl, policy::ObservationMode::kEcoAssist) + 5;
    topt.spec = {c.sequence_length, width};
    topt.max_size = c.replay_max_sequences;
    auto table = replay::Table::Load(out + "/checkpoint/replay.rplr", topt);
    ASSERT_TRUE(table.ok()) << table.status();
    *sequences = (*table)->size();
    auto sample = (*table)->TrySample(20);
    ASSERT_TRUE(sample.ok()) << sample.status();
    for (const replay::Sequence& q : *sample) {
      for (int t = 0; t < q.length; ++t) discounts->push_back(q.at(t, width - 2));
    }
    std::filesystem::remove_all(out);
  };
  int64_t per_step = 0, per_decision = 0;
  std::vector<float> d1, d5;
  replay_of(1, &per_step, &d1);
  replay_of(5, &per_decision, &d5);
  ASSERT_GT(per_step, 100);
  EXPECT_NEAR(double(per_decision) / per_step, 0.2, 0.02) << per_decision << " of " << per_step;
  const float step_discount = static_cast<float>(MpoConfig().discount);
  const float interval_discount = static_cast<float>(std::pow(MpoConfig().discount, 5));
  int intervals = 0;
  for (float d : d5) {
    // The episode's final row carries the per-step discount for bootstrapping.
    EXPECT_TRUE(d == interval_discount || d == step_discount) << d;
    intervals += d == interval_discount;
  }
  EXPECT_GT(intervals, 0);
  for (float d : d1) EXPECT_EQ(d, step_discount);
}

TEST(TrainTest, ResumeContinuesWhereTheCheckpointStopped) {
  const std::string out = OutDir();
  TrainConfig c = Tiny(policy::AgentKind::kRl);
  ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
  std::vector<std::string> first = Lines(out + "/curve.csv");
  c.cycles = 3;
  ASSERT_TRUE(RunTraining(c, out, /*resume=*/true, nullptr).ok());
  std::vector<std::string> resumed = Lines(out + "/curve.csv");
  ASSERT_EQ(resumed.size(), 4u);
  EXPECT_EQ(resumed[1], first[1]);
  EXPECT_EQ(resumed[2], first[2]);
  EXPECT_THAT(resumed[3], ::testing::StartsWith("3,"));
}

// A crash in the middle of a checkpoint leaves checkpoint.next (a half-written set) beside the
// complete checkpoint/: --resume removes it, says so, and continues exactly as from a clean one.
TEST(TrainTest, ResumeAfterACrashInTheMiddleOfACheckpointUsesTheCompleteOne) {
  namespace fs = std::filesystem;
  const std::string out = OutDir(), clean = out + "_clean";
  fs::remove_all(clean);
  TrainConfig c = Tiny(policy::AgentKind::kRl);
  c.cycles = 1;
  ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
  fs::copy(out, clean, fs::copy_options::recursive);
  fs::create_directories(out + "/checkpoint.next");
  fs::copy(out + "/checkpoint/networks.rplw", out + "/checkpoint.next/networks.rplw");
  std::ofstream(out + "/checkpoint.next/trainer_state.txt") << "next_cycle 9\n";
  c.cycles = 2;
  std::vector<std::string> log;
  TrainHooks hooks;
  hooks.log = [&](const std::string& line) { log.push_back(line); };
  ASSERT_TRUE(RunTraining(c, out, /*resume=*/true, nullptr, hooks).ok());
  ASSERT_EQ(log.size(), 1u);
  EXPECT_THAT(log[0], HasSubstr("removed " + out + "/checkpoint.next"));
  EXPECT_FALSE(fs::exists(out + "/checkpoint.next"));
  ASSERT_TRUE(RunTraining(c, clean, /*resume=*/true, nullptr).ok());
  std::vector<std::string> curve = Lines(out + "/curve.csv");
  ASSERT_EQ(curve.size(), 3u);
  EXPECT_THAT(curve[2], ::testing::StartsWith("2,"));
  // Resumed from the same complete checkpoint: the same cycle, updates, RNG and selection.
  auto text = [](const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  EXPECT_EQ(text(out + "/checkpoint/trainer_state.txt"),
            text(clean + "/checkpoint/trainer_state.txt"));
  EXPECT_THAT(text(out + "/checkpoint/trainer_state.txt"), HasSubstr("next_cycle 3"));
  std::vector<std::string> clean_curve = Lines(clean + "/curve.csv");
  ASSERT_EQ(clean_curve.size(), 3u);
  EXPECT_EQ(curve[2].substr(0, curve[2].find(',', 2)),
            clean_curve[2].substr(0, clean_curve[2].find(',', 2)));
  fs::remove_all(clean);
}

TEST(TrainTest, CorruptCheckpointIsAClearError) {
  const std::string out = OutDir();
  TrainConfig c = Tiny(policy::AgentKind::kRl);
  c.cycles = 1;
  ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
  std::ofstream(out + "/checkpoint/networks.rplw", std::ios::trunc) << "garbage";
  absl::Status s = RunTraining(c, out, true, nullptr);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.message()), HasSubstr("networks.rplw"));
}

// docs/results.md's runs were made on the paper's plant; their configs say so.
TEST(TrainTest, TheResultsConfigsNameThePaperPlant) {
  for (const char* name : {"rpl_small.yaml", "rl_small.yaml", "rpl_paper_nets.yaml"}) {
    auto c = LoadTrainConfig(std::string(RPL_SOURCE_DIR) + "/docs/results/" + name);
    ASSERT_TRUE(c.ok()) << name << ": " << c.status();
    const fleet_sim::SimConfig paper = fleet_sim::PaperSimConfig();
    EXPECT_EQ(c->sim.transmission.shift_model, paper.transmission.shift_model) << name;
    EXPECT_EQ(c->sim.source_policy.model, paper.source_policy.model) << name;
    EXPECT_EQ(c->sim.reward.tracking, paper.reward.tracking) << name;
    EXPECT_EQ(c->sim.reward.w_accel, paper.reward.w_accel) << name;
    EXPECT_EQ(c->sim.fleet.mass_kg, paper.fleet.mass_kg) << name;
    EXPECT_EQ(c->sim.observation, paper.observation) << name;
  }
}

TEST(TrainTest, TheDefaultPlantResultsConfigsLoadAsDocumented) {
  for (const char* name :
       {"default_rpl.yaml", "default_rpl_summed.yaml", "default_rl.yaml", "paperobs_rpl.yaml",
        "paperobs_rpl_summed.yaml", "paperobs_rl.yaml", "default_rpl_paper_sizes.yaml"}) {
    auto c = LoadTrainConfig(std::string(RPL_SOURCE_DIR) + "/docs/results/" + name);
    ASSERT_TRUE(c.ok()) << name << ": " << c.status();
    const std::string n = name;
    EXPECT_EQ(c->sim.observation, n.rfind("paperobs", 0) == 0 ? "paper" : "eco_assist") << name;
    EXPECT_EQ(c->sim.transmission.shift_model, "amt") << name;
    EXPECT_EQ(c->train_vehicles, 4) << name;
    EXPECT_EQ(c->gate.test, GateTest::kRelative) << name;
    EXPECT_EQ(c->gate.min_updates, 500) << name;
    EXPECT_EQ(c->mpo.policy.gear_head, n.find("summed") != std::string::npos
                                           ? policy::GearHead::kSummed
                                           : policy::GearHead::kPrior)
        << name;
  }
}

TEST(TrainTest, TheNewKeysAreReadAndBadValuesNamed) {
  const std::string dir = ::testing::TempDir();
  auto load = [&](const std::string& text) {
    const std::string path = dir + "/train_keys.yaml";
    std::ofstream(path) << text;
    return LoadTrainConfig(path);
  };
  auto c = load(
      "train_vehicles: 3\neval_runs: 2\ngate_min_updates: 7\ngate_test: absolute\n"
      "select_max_shift_ratio: 1.5\nmpo:\n  gear_residual: summed\n  source_gear_logit: 2\n"
      "  gear_temperature: 0.25\n  min_temperature: 0.01\n  min_alpha: 0.01\n"
      "  reward_center: -0.23\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->train_vehicles, 3);
  EXPECT_EQ(c->eval_runs, 2);
  EXPECT_EQ(c->gate.min_updates, 7);
  EXPECT_EQ(c->gate.test, GateTest::kAbsolute);
  EXPECT_DOUBLE_EQ(c->select_max_shift_ratio, 1.5);
  EXPECT_EQ(c->mpo.policy.gear_head, policy::GearHead::kSummed);
  EXPECT_DOUBLE_EQ(c->mpo.policy.source_gear_logit, 2.0);
  EXPECT_DOUBLE_EQ(c->mpo.gear_temperature, 0.25);
  EXPECT_DOUBLE_EQ(c->mpo.reward_center, -0.23);
  for (auto [text, what] : std::vector<std::pair<std::string, std::string>>{
           {"gate_test: sometimes\n", "gate_test 'sometimes'"},
           {"mpo:\n  gear_residual: both\n", "gear_residual 'both'"},
           {"train_vehicles: 0\n", "train_vehicles (0)"},
           {"gate_min_updates: -3\n", "gate_min_updates (-3)"},
           {"mpo:\n  min_alpha: 5\n", "mpo.min_alpha (5)"},
           {"mpo:\n  reward_center: -0.2\ncontroller:\n  decision_steps: 5\n",
            "mpo.reward_center (-0.2) is per plant step"}}) {
    auto bad = load(text);
    ASSERT_FALSE(bad.ok()) << text;
    EXPECT_NE(bad.status().message().find(what), std::string::npos) << bad.status();
  }
}

TEST(TrainTest, ConfigFileIsStrict) {
  const std::string dir = OutDir();
  std::filesystem::create_directories(dir);
  std::string p = dir + "/t.yaml";
  std::ofstream(p) << "agent: rpl\nmpo:\n  hidden_sizes: [32, 32]\n  num_sample: 4\n";
  auto c = LoadTrainConfig(p);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr(":4: unknown key 'mpo.num_sample'"));
  std::ofstream(p, std::ios::trunc) << "agent: ppo\n";
  EXPECT_THAT(std::string(LoadTrainConfig(p).status().message()), HasSubstr("'ppo'"));
  std::ofstream(p, std::ios::trunc)
      << "cycles: 3\nsim:\n  reward:\n    w_fuel: 2\nmpo:\n  hidden_sizes: [8]\n";
  auto ok = LoadTrainConfig(p);
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(ok->cycles, 3);
  EXPECT_EQ(ok->sim.reward.w_fuel, 2.0);
  EXPECT_EQ(ok->mpo.hidden_sizes, (std::vector<int64_t>{8}));
  // Layer widths are integers in [1, 4096]: a fraction, a number past int64 (once cast, undefined
  // behaviour) or a width that would allocate terabytes is an error naming the field.
  for (const auto& [sizes, message] : std::vector<std::pair<std::string, std::string>>{
           {"[32, 1.5]", ":1: mpo.hidden_sizes: expected an integer in the list, got"},
           {"[1e300]", "mpo.hidden_sizes: expected an integer"},
           {"[32, 1000000]", "mpo.hidden_sizes entry (1000000) must be in [1, 4096]"},
           {"[0]", "mpo.hidden_sizes entry (0) must be in [1, 4096]"}}) {
    std::ofstream(p, std::ios::trunc) << "mpo: {hidden_sizes: " << sizes << "}\n";
    auto bad = LoadTrainConfig(p);
    ASSERT_FALSE(bad.ok()) << sizes;
    EXPECT_THAT(std::string(bad.status().message()), HasSubstr(message)) << sizes;
  }
}

}  // namespace
}  // namespace rpl::learner
