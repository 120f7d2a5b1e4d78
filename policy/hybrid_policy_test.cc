#include "policy/hybrid_policy.h"

#include <cmath>

#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

Eigen::MatrixXd RandomRaw(int b, PolicyRng& rng) {
  Eigen::MatrixXd raw(kHeadSize, b);
  for (int i = 0; i < raw.size(); ++i) raw.data()[i] = 2.0 * rng.Uniform() - 1.0;
  return raw;
}

TEST(HybridPolicyTest, OutputsMapToTanhMeanBoundedStdAndNormalisedGearProbabilities) {
  HybridPolicyOptions o;
  Eigen::MatrixXd raw(kHeadSize, 2);
  raw.col(0) << 0.3, 0.0, 1, 2, 3;
  raw.col(1) << -20, 40, 0, -1, 0;
  HybridDistribution d = MakeDistribution(raw, o);
  EXPECT_NEAR(d.mean[0], std::tanh(0.3), 1e-15);
  EXPECT_NEAR(d.mean[1], -1.0, 1e-12);
  EXPECT_NEAR(d.std[0], o.min_std + (o.max_std - o.min_std) * 0.5, 1e-15);
  EXPECT_NEAR(d.std[1], o.max_std, 1e-12);
  for (int i = 0; i < 2; ++i) EXPECT_NEAR(d.log_probs.col(i).exp().sum(), 1.0, 1e-12);
  EXPECT_NEAR(std::exp(d.log_probs(1, 0)), std::exp(2.0) / (std::exp(1) + std::exp(2) + std::exp(3)),
              1e-12);
  EXPECT_EQ(Mode(d, 0).gear, 2);
  EXPECT_EQ(Mode(d, 1).gear, 0);
  EXPECT_EQ(Mode(d, 0).torque, d.mean[0]);
}

TEST(HybridPolicyTest, LogProbIsGaussianPlusCategorical) {
  PolicyRng rng(1);
  HybridDistribution d = MakeDistribution(RandomRaw(3, rng), HybridPolicyOptions());
  double t = 0.37;
  double z = (t - d.mean[1]) / d.std[1];
  double expected = -0.5 * z * z - std::log(d.std[1] * std::sqrt(2 * M_PI)) + d.log_probs(2, 1);
  EXPECT_NEAR(d.LogProb(1, t, 2), expected, 1e-12);
}

TEST(HybridPolicyTest, SamplesFollowTheDistribution) {
  PolicyRng rng(7);
  Eigen::MatrixXd raw(kHeadSize, 1);
  raw << 0.5, 0.2, -0.5, 1.0, 0.0;
  HybridDistribution d = MakeDistribution(raw, HybridPolicyOptions());
  const int n = 40000;
  double sum = 0, sq = 0;
  int counts[3] = {0, 0, 0};
  for (int k = 0; k < n; ++k) {
    HybridAction a = Sample(d, 0, rng);
    sum += a.torque;
    sq += a.torque * a.torque;
    ++counts[a.gear];
  }
  double mean = sum / n, sd = std::sqrt(sq / n - mean * mean);
  EXPECT_NEAR(mean, d.mean[0], 0.01);
  EXPECT_NEAR(sd, d.std[0], 0.01);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(counts[k] / double(n), std::exp(d.log_probs(k, 0)), 0.01);
}

TEST(HybridPolicyTest, SameSeedSameSamples) {
  PolicyRng a(3), b(3), c(4);
  EXPECT_EQ(a.Normal(), b.Normal());
  EXPECT_NE(a.Next(), c.Next());
}

// The M-step loss of a random batch and its analytic gradient.
struct Problem {
  MStepBatch batch;
  MStepMultipliers alpha{0.7, 1.3, 0.4};
  Eigen::MatrixXd raw;
};

Problem MakeProblem(int b, int m, uint64_t seed) {
  PolicyRng rng(seed);
  Problem p;
  p.raw = RandomRaw(b, rng);
  p.batch.target = MakeDistribution(RandomRaw(b, rng), HybridPolicyOptions());
  p.batch.torque.resize(b, m);
  p.batch.gear.resize(b, m);
  p.batch.weights.resize(b, m);
  for (int i = 0; i < b; ++i) {
    for (int j = 0; j < m; ++j) {
      HybridAction a = Sample(p.batch.target, i, rng);
      p.batch.torque(i, j) = a.torque;
      p.batch.gear(i, j) = a.gear;
      p.batch.weights(i, j) = 0.1 + rng.Uniform();
    }
    p.batch.weights.row(i) /= p.batch.weights.row(i).sum();
  }
  return p;
}

TEST(HybridPolicyTest, MStepGradientMatchesFiniteDifferences) {
  HybridPolicyOptions o;
  Problem p = MakeProblem(4, 6, 11);
  MStepResult r = MStepLoss(p.raw, p.batch, p.alpha, o);
  const double h = 1e-6;
  for (int k = 0; k < p.raw.size(); ++k) {
    Eigen::MatrixXd plus = p.raw, minus = p.raw;
    plus.data()[k] += h;
    minus.data()[k] -= h;
    double numeric = (MStepLoss(plus, p.batch, p.alpha, o).loss -
                      MStepLoss(minus, p.batch, p.alpha, o).loss) / (2 * h);
    double analytic = r.grad_raw.data()[k];
    EXPECT_NEAR(analytic, numeric, 1e-6 * std::max(1.0, std::abs(numeric))) << k;
  }
}

TEST(HybridPolicyTest, KlTermsVanishWhenOnlineEqualsTarget) {
  HybridPolicyOptions o;
  Problem p = MakeProblem(5, 4, 2);
  p.batch.target = MakeDistribution(p.raw, o);
  MStepResult r = MStepLoss(p.raw, p.batch, p.alpha, o);
  EXPECT_NEAR(r.kl_mean, 0.0, 1e-15);
  EXPECT_NEAR(r.kl_std, 0.0, 1e-12);
  EXPECT_NEAR(r.kl_gear, 0.0, 1e-12);
}

TEST(HybridPolicyTest, MStepDescentMovesTheMeanTowardHighWeightActions) {
  HybridPolicyOptions o;
  MStepBatch batch;
  Eigen::MatrixXd raw = Eigen::MatrixXd::Zero(kHeadSize, 1);
  batch.target = MakeDistribution(raw, o);
  batch.torque.resize(1, 2);
  batch.torque << -0.5, 0.5;
  batch.gear.resize(1, 2);
  batch.gear << 0, 2;
  batch.weights.resize(1, 2);
  batch.weights << 0.1, 0.9;
  MStepResult r = MStepLoss(raw, batch, {0.0, 0.0, 0.0}, o);
  EXPECT_LT(r.grad_raw(0, 0), 0.0);  // descent raises the mean
  EXPECT_LT(r.grad_raw(4, 0), 0.0);  // and the logit of the upshift
  EXPECT_GT(r.grad_raw(2, 0), 0.0);
}

TEST(HybridPolicyTest, OptionsValidateTheStdRange) {
  HybridPolicyOptions o;
  o.min_std = 0.0;
  EXPECT_FALSE(o.Validate().ok());
  o.min_std = 0.5;
  o.max_std = 0.4;
  EXPECT_FALSE(o.Validate().ok());
}

}  // namespace
}  // namespace rpl::policy
