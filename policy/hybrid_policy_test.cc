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
  EXPECT_NEAR(std::exp(d.log_probs(1, 0)),
              std::exp(2.0) / (std::exp(1) + std::exp(2) + std::exp(3)), 1e-12);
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
