#include "learner/mpo_learner.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "policy/controller.h"
#include "policy/weights.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;

// A one-step problem: reward -(torque - 0.4)^2 - 0.5 * [gear != +1], no bootstrapping. Every
// batch is sampled from the learner's current policy.
SequenceBatch ToyBatch(MpoLearner& l, policy::PolicyRng& rng, int sequences) {
  const StepLayout& lay = l.layout();
  SequenceBatch b;
  b.num_sequences = sequences;
  b.length = 2;
  b.data.assign(size_t(sequences) * 2 * lay.width(), 0.0f);
  Eigen::MatrixXf obs = Eigen::MatrixXf::Constant(lay.obs_size, 1, 0.5f);
  policy::HybridDistribution d = l.Policy(obs);
  for (int s = 0; s < sequences; ++s) {
    float* step = &b.data[size_t(s) * 2 * lay.width()];
    policy::HybridAction a = policy::Sample(d, 0, rng);
    for (int k = 0; k < lay.obs_size; ++k) step[k] = step[lay.width() + k] = 0.5f;
    step[lay.torque()] = static_cast<float>(a.torque);
    step[lay.gear()] = static_cast<float>(a.gear);
    double t = std::clamp(a.torque, -1.0, 1.0);
    step[lay.reward()] = static_cast<float>(-(t - 0.4) * (t - 0.4) - (a.gear != 2 ? 0.5 : 0.0));
    step[lay.discount()] = 0.0f;
    step[lay.log_prob()] = static_cast<float>(d.LogProb(0, a.torque, a.gear));
    step[lay.width() + lay.gear()] = 1.0f;
  }
  return b;
}

MpoConfig ToyConfig() {
  MpoConfig c;
  c.hidden_sizes = {32, 32};
  c.actor_learning_rate = 3e-3;
  c.critic_learning_rate = 3e-3;
  c.num_samples = 20;
  c.target_update_period = 10;
  c.initial_std = 0.3;
  c.initial_keep_gear_logit = 0.0;
  c.epsilon_std = 0.01;
  c.seed = 3;
  return c;
}

// 600 updates of a learner made with `config` on the one-step problem; the learner, whose mode
// the caller checks.
std::unique_ptr<MpoLearner> TrainOnTheOneStepProblem(const MpoConfig& config) {
  auto l = MpoLearner::Create(2, config, /*residual=*/false);
  EXPECT_TRUE(l.ok()) << l.status();
  if (!l.ok()) return nullptr;
  policy::PolicyRng rng(5);
  for (int u = 0; u < 600; ++u) {
    auto st = (*l)->Update(ToyBatch(**l, rng, 64));
    EXPECT_TRUE(st.ok()) << st.status();
    if (!st.ok()) return nullptr;
  }
  return *std::move(l);
}

void ExpectTheOneStepOptimum(const MpoLearner& l) {
  Eigen::MatrixXf obs = Eigen::MatrixXf::Constant(2, 1, 0.5f);
  policy::HybridAction mode = policy::Mode(l.Policy(obs), 0);
  EXPECT_NEAR(mode.torque, 0.4, 0.05);
  EXPECT_EQ(mode.gear, 2);
}

TEST(MpoLearnerTest, ConvergesToTheKnownOptimumOfAOneStepProblem) {
  std::unique_ptr<MpoLearner> l = TrainOnTheOneStepProblem(ToyConfig());
  ASSERT_NE(l, nullptr);
  ExpectTheOneStepOptimum(*l);
}

// A contextual bandit seen through multi-step sequences: the observation is random each step
// and independent of the actions, reward -(torque - 0.5 obs)^2 - 0.5 [gear != +1], bootstrapped
// with discount gamma through Retrace. The optimum depends on the state.
double ContextualError(double gamma, int length, int updates, int* gear_ok) {
  MpoConfig c = ToyConfig();
  c.hidden_sizes = {64, 64};
  c.actor_learning_rate = 1e-3;
  c.critic_learning_rate = 1e-3;
  c.target_update_period = 20;
  c.discount = gamma;
  auto made = MpoLearner::Create(2, c, false);
  EXPECT_TRUE(made.ok());
  MpoLearner& l = **made;
  policy::PolicyRng rng(1);
  const StepLayout& lay = l.layout();
  const int seqs = 32;
  for (int u = 0; u < updates; ++u) {
    SequenceBatch b;
    b.num_sequences = seqs;
    b.length = length;
    b.data.assign(size_t(seqs) * length * lay.width(), 0.0f);
    Eigen::MatrixXf obs(2, seqs * length);
    for (int k = 0; k < seqs * length; ++k) {
      obs(0, k) = static_cast<float>(2 * rng.Uniform() - 1);
      obs(1, k) = 0.3f;
    }
    policy::HybridDistribution d = l.Policy(obs);
    for (int k = 0; k < seqs * length; ++k) {
      float* st = &b.data[size_t(k) * lay.width()];
      policy::HybridAction a = policy::Sample(d, k, rng);
      double t = std::clamp(a.torque, -1.0, 1.0);
      st[0] = obs(0, k);
      st[1] = obs(1, k);
      st[lay.torque()] = static_cast<float>(a.torque);
      st[lay.gear()] = static_cast<float>(a.gear);
      st[lay.reward()] = static_cast<float>(-(t - 0.5 * obs(0, k)) * (t - 0.5 * obs(0, k)) -
                                            (a.gear != 2 ? 0.5 : 0.0));
      st[lay.discount()] = static_cast<float>(gamma);
      st[lay.log_prob()] = static_cast<float>(d.LogProb(k, a.torque, a.gear));
    }
    EXPECT_TRUE(l.Update(b).ok());
  }
  double err = 0;
  *gear_ok = 0;
  for (int k = 0; k <= 20; ++k) {
    Eigen::MatrixXf o(2, 1);
    o << -1.0f + 0.1f * k, 0.3f;
    policy::HybridAction m = policy::Mode(l.Policy(o), 0);
    err += std::abs(m.torque - 0.5 * o(0, 0)) / 21;
    *gear_ok += m.gear == 2;
  }
  return err;
}

TEST(MpoLearnerTest, LearnsAStateDependentOptimumFromOneStepSequences) {
  int gear_ok;
  EXPECT_LT(ContextualError(0.0, 2, 800, &gear_ok), 0.06);
  EXPECT_EQ(gear_ok, 21);
}

TEST(MpoLearnerTest, LearnsTheSameOptimumThroughBootstrappedMultiStepReturns) {
  int gear_ok;
  EXPECT_LT(ContextualError(0.9, 8, 800, &gear_ok), 0.08);
  EXPECT_EQ(gear_ok, 21);
}

TEST(MpoLearnerTest, ResidualActorStartsAtZeroMean) {
  MpoConfig c = ToyConfig();
  c.initial_keep_gear_logit = 2.0;
  c.policy.gear_head = policy::GearHead::kSummed;  // the paper's residual: "keep" favoured
  auto l = MpoLearner::Create(6, c, /*residual=*/true);
  ASSERT_TRUE(l.ok());
  Eigen::MatrixXf obs = Eigen::MatrixXf::Random(6, 4);
  policy::HybridDistribution d = (*l)->Policy(obs);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(d.mean[i], 0.0);
    EXPECT_NEAR(d.std[i], ToyConfig().initial_std, 1e-6);
    EXPECT_EQ(policy::Mode(d, i).gear, 1);
  }
}

TEST(MpoLearnerTest, CheckpointRestoresExactlyAndRejectsCorruption) {
  const std::string dir =
      (std::filesystem::path(::testing::TempDir()) / "mpo_learner_ckpt").string();
  std::filesystem::remove_all(dir);
  auto a = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(a.ok());
  policy::PolicyRng rng(9);
  for (int u = 0; u < 5; ++u) ASSERT_TRUE((*a)->Update(ToyBatch(**a, rng, 16)).ok());
  ASSERT_TRUE((*a)->Save(dir).ok());
  auto b = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(b.ok());
  ASSERT_TRUE((*b)->Restore(dir).ok());
  EXPECT_EQ((*b)->num_updates(), 5);
  policy::PolicyRng r1(11), r2(11);
  SequenceBatch batch = ToyBatch(**a, r1, 16);
  auto sa = (*a)->Update(batch);
  auto sb = (*b)->Update(batch);
  ASSERT_TRUE(sa.ok() && sb.ok());
  EXPECT_EQ(sa->critic_loss, sb->critic_loss);
  EXPECT_EQ((*a)->actor().Parameters(), (*b)->actor().Parameters());

  // A flipped byte in the learner state is a checksum error; nothing changes.
  {
    std::fstream f(dir + "/learner_state.bin", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(20);
    f.put('\x7f');
  }
  auto before = (*b)->actor().Parameters();
  absl::Status s = (*b)->Restore(dir);
  EXPECT_THAT(std::string(s.message()), HasSubstr("checksum"));
  EXPECT_EQ((*b)->actor().Parameters(), before);
  // Another architecture is refused.
  MpoConfig other = ToyConfig();
  other.hidden_sizes = {16};
  auto c = MpoLearner::Create(2, other, false);
  ASSERT_TRUE(c.ok());
  EXPECT_FALSE((*c)->Restore(dir).ok());
  // So is another observation size (another agent or sim.observation), naming both.
  auto d = MpoLearner::Create(3, ToyConfig(), false);
  ASSERT_TRUE(d.ok());
  s = (*d)->Restore(dir);
  EXPECT_THAT(std::string(s.message()),
              HasSubstr("networks.rplw: the checkpoint's networks read 2-float observations, "
                        "this learner's 3"));
  std::filesystem::remove_all(dir);
}

// Found by fuzz/learner_checkpoint_fuzz.cc (a mutated learner_state.bin with its checksum
// made right; fuzz/corpus/learner_checkpoint/regression_*): a negative update count or a
// non-finite dual variable was restored as is. Both are errors naming the file; nothing
// changes.
TEST(MpoLearnerTest, RestoreRejectsANegativeUpdateCountAndNonFiniteDuals) {
  const std::string dir =
      (std::filesystem::path(::testing::TempDir()) / "mpo_learner_bad_state").string();
  std::filesystem::remove_all(dir);
  auto a = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE((*a)->Save(dir).ok());
  const std::string path = dir + "/learner_state.bin";
  std::string good;
  {
    std::ifstream in(path, std::ios::binary);
    good.assign(std::istreambuf_iterator<char>(in), {});
  }
  // Layout: magic "RPLS" (4), u32 version, i64 updates (offset 8), f64 critic error average,
  // u64 rng state, 4 f64 duals (offset 32), ..., u64 FNV-1a of everything before.
  auto write_patched = [&](size_t offset, const void* value, size_t n) {
    std::string b = good;
    std::memcpy(&b[offset], value, n);
    const uint64_t sum = policy::Fnv1a64(absl::string_view(b.data(), b.size() - 8));
    std::memcpy(&b[b.size() - 8], &sum, 8);
    std::ofstream(path, std::ios::binary | std::ios::trunc) << b;
  };
  auto b = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(b.ok());
  const int64_t negative = -1;
  write_patched(8, &negative, 8);
  absl::Status s = (*b)->Restore(dir);
  EXPECT_THAT(std::string(s.message()), HasSubstr(path + ": update count -1 has to be >= 0"));
  const double nan = std::nan("");
  write_patched(32 + 8, &nan, 8);
  s = (*b)->Restore(dir);
  EXPECT_THAT(std::string(s.message()), HasSubstr(path + ": dual variable 1 is not finite"));
  EXPECT_EQ((*b)->num_updates(), 0);
  std::filesystem::remove_all(dir);
}

// critic_block_columns is a speed setting: blocks of 7 columns (many, the last one short) and
// one block for all N * M = 640 samples give the same updates.
TEST(MpoLearnerTest, CriticBlockSizeOnlyChangesSpeed) {
  MpoConfig small = ToyConfig(), large = ToyConfig();
  small.critic_block_columns = 7;
  large.critic_block_columns = 1 << 20;
  auto a = MpoLearner::Create(2, small, false);
  auto b = MpoLearner::Create(2, large, false);
  ASSERT_TRUE(a.ok() && b.ok());
  policy::PolicyRng rng(13);
  for (int u = 0; u < 3; ++u) {
    SequenceBatch batch = ToyBatch(**a, rng, 16);
    auto sa = (*a)->Update(batch);
    auto sb = (*b)->Update(batch);
    ASSERT_TRUE(sa.ok() && sb.ok());
    EXPECT_NEAR(sa->critic_loss, sb->critic_loss, 1e-6 * std::abs(sb->critic_loss)) << u;
    EXPECT_NEAR(sa->q_mean, sb->q_mean, 1e-6 * (1 + std::abs(sb->q_mean))) << u;
    EXPECT_NEAR(sa->temperature, sb->temperature, 1e-9) << u;
  }
  const std::vector<float> pa = (*a)->actor().Parameters(), pb = (*b)->actor().Parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) ASSERT_NEAR(pa[i], pb[i], 1e-6f) << i;
}

TEST(MpoLearnerTest, BatchOfTheWrongShapeIsAnError) {
  auto l = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(l.ok());
  SequenceBatch b;
  b.num_sequences = 2;
  b.length = 3;
  b.data.assign(10, 0.0f);
  EXPECT_THAT(std::string((*l)->Update(b).status().message()), HasSubstr("expected"));
}

// Clipped double Q (mpo.num_critics 2): the learner still finds the optimum, checkpoints both
// critics and their optimiser, and a checkpoint is only restored into a learner with as many.
TEST(MpoLearnerTest, TwoCriticsFindTheOptimumAndCheckpointBoth) {
  MpoConfig c2 = ToyConfig();
  c2.num_critics = 2;
  std::unique_ptr<MpoLearner> learner = TrainOnTheOneStepProblem(c2);
  ASSERT_NE(learner, nullptr);
  ExpectTheOneStepOptimum(*learner);

  const std::string dir =
      (std::filesystem::path(::testing::TempDir()) / "mpo_learner_two_critics").string();
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(learner->Save(dir).ok());
  auto b = MpoLearner::Create(2, c2, false);
  ASSERT_TRUE(b.ok());
  ASSERT_TRUE((*b)->Restore(dir).ok());
  policy::PolicyRng r1(11);
  SequenceBatch batch = ToyBatch(*learner, r1, 16);
  auto sa = learner->Update(batch);
  auto sb = (*b)->Update(batch);
  ASSERT_TRUE(sa.ok() && sb.ok());
  EXPECT_EQ(sa->critic_loss, sb->critic_loss);  // both critics and their Adam moments restored
  EXPECT_EQ(learner->actor().Parameters(), (*b)->actor().Parameters());

  auto one = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(one.ok());
  const auto before = (*one)->actor().Parameters();
  absl::Status s = (*one)->Restore(dir);
  EXPECT_THAT(std::string(s.message()),
              HasSubstr("the checkpoint has 2 critic(s), this learner's mpo.num_critics is 1"));
  EXPECT_EQ((*one)->actor().Parameters(), before);
  std::filesystem::remove_all(dir);
}

// mpo.reward_center c: a learner that sees every reward raised by c and subtracts c learns what
// a learner without centering learns from the rewards as they were.
TEST(MpoLearnerTest, RewardCenterIsSubtractedFromEveryReward) {
  MpoConfig centred = ToyConfig();
  centred.reward_center = -0.75;
  auto a = MpoLearner::Create(2, ToyConfig(), false);
  auto b = MpoLearner::Create(2, centred, false);
  ASSERT_TRUE(a.ok() && b.ok());
  const int reward = (*a)->layout().reward(), width = (*a)->layout().width();
  // The batch with every reward moved by the centre (-0.75).
  auto shifted = [&](SequenceBatch b) {
    for (int s = 0; s < b.num_sequences * b.length; ++s)
      b.data[size_t(s) * width + reward] -= 0.75f;
    return b;
  };
  policy::PolicyRng rng(17);
  for (int u = 0; u < 5; ++u) {
    SequenceBatch batch = ToyBatch(**a, rng, 16);
    SequenceBatch raised = shifted(batch);
    auto sa = (*a)->Update(batch);
    auto sb = (*b)->Update(raised);
    ASSERT_TRUE(sa.ok() && sb.ok());
    EXPECT_NEAR(sa->critic_loss, sb->critic_loss, 1e-4 * (1 + sa->critic_loss)) << u;
    EXPECT_NEAR(sa->q_mean, sb->q_mean, 1e-4) << u;
  }
  const std::vector<float> pa = (*a)->actor().Parameters(), pb = (*b)->actor().Parameters();
  for (size_t i = 0; i < pa.size(); ++i) ASSERT_NEAR(pa[i], pb[i], 1e-4f) << i;
  // Without the subtraction the raised rewards are another problem: the first update's critic
  // loss is off by about the shift squared.
  auto c = MpoLearner::Create(2, ToyConfig(), false);
  auto d = MpoLearner::Create(2, ToyConfig(), false);
  ASSERT_TRUE(c.ok() && d.ok());
  policy::PolicyRng rng2(17);
  SequenceBatch batch = ToyBatch(**c, rng2, 16);
  SequenceBatch raised = shifted(batch);
  auto sc = (*c)->Update(batch);
  auto sd = (*d)->Update(raised);
  ASSERT_TRUE(sc.ok() && sd.ok());
  EXPECT_GT(std::abs(sd->critic_loss - sc->critic_loss), 0.1);
}

TEST(MpoConfigTest, ValidateNamesTheField) {
  MpoConfig c;
  c.epsilon_std = 0;
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("mpo.epsilon_std"));
  c = MpoConfig();
  c.initial_std = 5;
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("mpo.initial_std"));
  c = MpoConfig();
  c.num_critics = 3;
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("mpo.num_critics"));
  c = MpoConfig();
  c.reward_center = std::numeric_limits<double>::infinity();
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("mpo.reward_center"));
}

}  // namespace
}  // namespace rpl::learner

namespace rpl::learner {
namespace {

// The bias-free gear head (mpo.gear_residual: prior). A one-step RPL problem in the paper's
// state (6 inputs, the source's gear change +1 in row 5): reward -(torque)^2 + gear_bonus[g]
// + noise. The source is at its optimum torque; the gears' values differ by gear_bonus only.
struct GearProblem {
  double bonus[3] = {0.0, 0.0, 0.0};
  double noise = 0.0;  // std of the reward noise
  // A critic error: per-gear offsets of this std, drawn afresh every 500 updates (what the
  // critic learns of them is an error of its gear values that comes and goes).
  double critic_error = 0.0;
  double offset[3] = {0.0, 0.0, 0.0};
  void Redraw(std::mt19937_64& gen) {
    std::normal_distribution<double> e(0.0, std::max(critic_error, 1e-12));
    for (double& o : offset) o = critic_error > 0 ? e(gen) : 0.0;
  }
};

SequenceBatch GearBatch(MpoLearner& l, policy::PolicyRng& rng, std::mt19937_64& gen,
                        const GearProblem& p, int sequences) {
  const StepLayout& lay = l.layout();
  SequenceBatch b;
  b.num_sequences = sequences;
  b.length = 2;
  b.data.assign(size_t(sequences) * 2 * lay.width(), 0.0f);
  Eigen::MatrixXf obs = Eigen::MatrixXf::Constant(lay.obs_size, 1, 0.3f);
  obs(policy::kSourceGearChangeRow, 0) = 1.0f;
  policy::HybridDistribution d = l.Policy(obs);
  std::normal_distribution<double> noise(0.0, std::max(p.noise, 1e-12));
  for (int s = 0; s < sequences; ++s) {
    float* step = &b.data[size_t(s) * 2 * lay.width()];
    policy::HybridAction a = policy::Sample(d, 0, rng);
    for (int k = 0; k < lay.obs_size; ++k) step[k] = step[lay.width() + k] = obs(k, 0);
    step[lay.torque()] = static_cast<float>(a.torque);
    step[lay.gear()] = static_cast<float>(a.gear);
    const double t = std::clamp(a.torque, -1.0, 1.0);
    step[lay.reward()] = static_cast<float>(-t * t + p.bonus[a.gear] + p.offset[a.gear] +
                                            (p.noise > 0 ? noise(gen) : 0.0));
    step[lay.discount()] = 0.0f;
    step[lay.log_prob()] = static_cast<float>(d.LogProb(0, a.torque, a.gear));
    step[lay.width() + lay.gear()] = 1.0f;
  }
  return b;
}

MpoConfig GearConfig(policy::GearHead head) {
  MpoConfig c = ToyConfig();
  c.hidden_sizes = {16};
  c.num_samples = 8;
  c.policy.gear_head = head;
  c.initial_std = 0.2;
  // eta_g = 1 x max(critic RMS error, 0.1): here the floor, 0.1 (price kappa x 0.1 = 0.3).
  c.gear_temperature = 1.0;
  c.min_gear_temperature_scale = 0.1;
  return c;
}

// The mode's gear index at the test state.
int ModeGear(const MpoLearner& l) {
  Eigen::MatrixXf obs = Eigen::MatrixXf::Constant(l.layout().obs_size, 1, 0.3f);
  obs(policy::kSourceGearChangeRow, 0) = 1.0f;
  return policy::Mode(l.Policy(obs), 0).gear;
}

TEST(GearPriorTest, StartsFromTheSourcePriorAlone) {
  auto l = MpoLearner::Create(6, GearConfig(policy::GearHead::kPrior), /*residual=*/true);
  ASSERT_TRUE(l.ok()) << l.status();
  Eigen::MatrixXf obs = Eigen::MatrixXf::Constant(6, 1, 0.3f);
  obs(policy::kSourceGearChangeRow, 0) = -1.0f;
  policy::HybridDistribution d = (*l)->Policy(obs);
  const double kappa = GearConfig(policy::GearHead::kPrior).policy.source_gear_logit;
  EXPECT_NEAR(std::exp(d.log_probs(0, 0)), std::exp(kappa) / (std::exp(kappa) + 2), 1e-9);
  EXPECT_NEAR(d.log_probs(1, 0), d.log_probs(2, 0), 1e-12);
}

// Updates `c`'s learner 10,000 times on three gears of equal true value with a critic that
// errs by 0.03 (per-gear offsets that come and go); the checks, every 500 updates, at which
// the mode was off the source's change.
int ChecksOffTheSource(const MpoConfig& c) {
  auto l = MpoLearner::Create(6, c, true);
  EXPECT_TRUE(l.ok()) << l.status();
  if (!l.ok()) return -1;
  policy::PolicyRng rng(11);
  std::mt19937_64 gen(12);
  GearProblem p;
  p.critic_error = 0.03;
  int off = 0;
  for (int u = 1; u <= 10000; ++u) {
    if (u % 500 == 1) p.Redraw(gen);
    auto st = (*l)->Update(GearBatch(**l, rng, gen, p, 16));
    EXPECT_TRUE(st.ok()) << st.status();
    if (!st.ok()) return -1;
    if (u % 500 == 0 && ModeGear(**l) != 2) ++off;
  }
  return off;
}

// Three gears of equal true value, a critic that errs by 0.03: the mode stays on the source's
// change over 10,000 updates.
TEST(GearPriorTest, NullAdvantageKeepsTheModeOnTheSource) {
  EXPECT_EQ(ChecksOffTheSource(GearConfig(policy::GearHead::kPrior)), 0);
}

// The converse: a real advantage (0.5, above the price kappa * gear_temperature = 0.3) of the
// gear the source does not pick moves the mode there.
TEST(GearPriorTest, ARealAdvantageMovesTheMode) {
  auto l = MpoLearner::Create(6, GearConfig(policy::GearHead::kPrior), true);
  ASSERT_TRUE(l.ok()) << l.status();
  policy::PolicyRng rng(11);
  std::mt19937_64 gen(12);
  GearProblem p;
  p.noise = 0.03;
  p.bonus[0] = 0.5;
  for (int u = 1; u <= 3000; ++u) ASSERT_TRUE((*l)->Update(GearBatch(**l, rng, gen, p, 16)).ok());
  EXPECT_EQ(ModeGear(**l), 0);
}

// What the null-advantage test guards against: priced at nothing (a gear temperature 50 times
// smaller: kappa * 0.002 = 0.006, below the critic's 0.03 error), the same noise moves the
// mode off the source within the same 10,000 updates.
TEST(GearPriorTest, WithoutAPriceTheCriticsErrorMovesTheMode) {
  MpoConfig c = GearConfig(policy::GearHead::kPrior);
  c.gear_temperature = 0.02;
  EXPECT_GT(ChecksOffTheSource(c), 0);
}

// Floors: a multiplier the optimiser drove to its floor while its constraint was slack rises
// again once the constraint is violated, and the KL is back within its bound within 200
// updates.
TEST(MpoLearnerTest, AMultiplierRecoversFromItsFloorWithin200Updates) {
  MpoConfig c = ToyConfig();
  c.epsilon_mean = 1e-3;
  c.initial_alpha_mean = 0.01;
  c.min_alpha = 1e-3;
  auto l = MpoLearner::Create(2, c, false);
  ASSERT_TRUE(l.ok()) << l.status();
  policy::PolicyRng rng(5);
  const StepLayout& lay = (*l)->layout();
  // Slack: every action is worth the same, the policy has no reason to move; alpha_mean
  // sinks to its floor.
  UpdateStats st;
  for (int u = 0; u < 1500; ++u) {
    SequenceBatch b = ToyBatch(**l, rng, 64);
    for (int s = 0; s < b.num_sequences; ++s)
      b.data[size_t(s) * 2 * lay.width() + lay.reward()] = 0;
    auto s = (*l)->Update(b);
    ASSERT_TRUE(s.ok());
    st = *s;
  }
  EXPECT_GE(st.alpha_mean, c.min_alpha);
  EXPECT_LT(st.alpha_mean, 0.01);
  const double slack_alpha = st.alpha_mean;
  // Violated: move the optimum far (reward -(t + 0.6)^2 via negated torques in the batch).
  int back_within = -1, violated = 0;
  for (int u = 0; u < 200; ++u) {
    SequenceBatch b = ToyBatch(**l, rng, 64);
    for (int s = 0; s < b.num_sequences; ++s) {
      float* step = &b.data[size_t(s) * 2 * lay.width()];
      const double t = std::clamp(double(step[lay.torque()]), -1.0, 1.0);
      step[lay.reward()] = static_cast<float>(-(t + 0.6) * (t + 0.6));
    }
    auto s = (*l)->Update(b);
    ASSERT_TRUE(s.ok());
    if (s->kl_mean > c.epsilon_mean) ++violated;
    if (violated > 0 && s->kl_mean <= 2 * c.epsilon_mean && back_within < 0 && u > 10) {
      back_within = u;
    }
    st = *s;
  }
  EXPECT_GT(violated, 0);
  EXPECT_GE(back_within, 0) << "KL still " << st.kl_mean << " alpha " << st.alpha_mean;
  EXPECT_GT(st.alpha_mean, 2 * slack_alpha);
}

}  // namespace
}  // namespace rpl::learner
