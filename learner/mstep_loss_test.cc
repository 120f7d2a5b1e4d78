#include "learner/mstep_loss.h"

#include <algorithm>
#include <cmath>

#include "gtest/gtest.h"

namespace rpl::learner {
namespace {

using policy::HybridAction;
using policy::HybridPolicyOptions;
using policy::kHeadSize;
using policy::MakeDistribution;
using policy::PolicyRng;

Eigen::MatrixXd RandomRaw(int b, PolicyRng& rng) {
  Eigen::MatrixXd raw(kHeadSize, b);
  for (int i = 0; i < raw.size(); ++i) raw.data()[i] = 2.0 * rng.Uniform() - 1.0;
  return raw;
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
      HybridAction a = policy::Sample(p.batch.target, i, rng);
      p.batch.torque(i, j) = a.torque;
      p.batch.gear(i, j) = a.gear;
      p.batch.weights(i, j) = 0.1 + rng.Uniform();
    }
    p.batch.weights.row(i) /= p.batch.weights.row(i).sum();
  }
  return p;
}

TEST(MStepLossTest, GradientMatchesFiniteDifferences) {
  HybridPolicyOptions o;
  Problem p = MakeProblem(4, 6, 11);
  MStepResult r = MStepLoss(p.raw, p.batch, p.alpha, o);
  const double h = 1e-6;
  for (int k = 0; k < p.raw.size(); ++k) {
    Eigen::MatrixXd plus = p.raw, minus = p.raw;
    plus.data()[k] += h;
    minus.data()[k] -= h;
    double numeric =
        (MStepLoss(plus, p.batch, p.alpha, o).loss - MStepLoss(minus, p.batch, p.alpha, o).loss) /
        (2 * h);
    double analytic = r.grad_raw.data()[k];
    EXPECT_NEAR(analytic, numeric, 1e-6 * std::max(1.0, std::abs(numeric))) << k;
  }
}

TEST(MStepLossTest, KlTermsVanishWhenOnlineEqualsTarget) {
  HybridPolicyOptions o;
  Problem p = MakeProblem(5, 4, 2);
  p.batch.target = MakeDistribution(p.raw, o);
  MStepResult r = MStepLoss(p.raw, p.batch, p.alpha, o);
  EXPECT_NEAR(r.kl_mean, 0.0, 1e-15);
  EXPECT_NEAR(r.kl_std, 0.0, 1e-12);
  EXPECT_NEAR(r.kl_gear, 0.0, 1e-12);
}

TEST(MStepLossTest, DescentMovesTheMeanTowardHighWeightActions) {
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

}  // namespace
}  // namespace rpl::learner
