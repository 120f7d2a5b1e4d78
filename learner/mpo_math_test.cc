#include "learner/mpo_math.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <random>
#include <vector>

#include "absl/types/span.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/adam.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;

Eigen::ArrayXXd Uniform(std::mt19937_64& rng, Eigen::Index rows, Eigen::Index cols, double lo,
                        double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  Eigen::ArrayXXd a(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) a(i, j) = u(rng);
  }
  return a;
}

double RelativeError(double a, double b) {
  return std::abs(a - b) / std::max({std::abs(a), std::abs(b), 1e-300});
}

// Central difference of f at x with a step relative to |x|.
double CentralDifference(const std::function<double(double)>& f, double x) {
  const double h = 1e-5 * std::max(1.0, std::abs(x));
  return (f(x + h) - f(x - h)) / (2 * h);
}

// Checks grad(i, j) = d value(i, 0 or j) / d param(i, j) by central differences, where value
// is recomputed by `eval` from a perturbed parameter array.
void ExpectGradientMatchesFiniteDifferences(
    const Eigen::ArrayXXd& param, const Eigen::ArrayXXd& grad, bool value_per_row,
    const std::function<Eigen::ArrayXXd(const Eigen::ArrayXXd&)>& eval) {
  for (Eigen::Index i = 0; i < param.rows(); ++i) {
    for (Eigen::Index j = 0; j < param.cols(); ++j) {
      const Eigen::Index vj = value_per_row ? 0 : j;
      const double fd = CentralDifference(
          [&](double x) {
            Eigen::ArrayXXd p = param;
            p(i, j) = x;
            return eval(p)(i, vj);
          },
          param(i, j));
      EXPECT_LT(RelativeError(fd, grad(i, j)), 1e-6)
          << "at (" << i << ", " << j << "): fd " << fd << " analytic " << grad(i, j);
    }
  }
}

// ---------------------------------------------------------------------------------------------

TEST(TemperatureEStepTest, MatchesReferenceValues) {
  const EStepResult e = TemperatureEStep(Eigen::ArrayXXd{{1.0, 2.0, 3.0}}, 1.0, 0.1);
  ASSERT_EQ(e.weights.rows(), 1);
  ASSERT_EQ(e.weights.cols(), 3);
  EXPECT_NEAR(e.weights(0, 0), 0.090031, 1e-6);
  EXPECT_NEAR(e.weights(0, 1), 0.244728, 1e-6);
  EXPECT_NEAR(e.weights(0, 2), 0.665241, 1e-6);
  EXPECT_NEAR(e.loss, 2.408994, 1e-5 * 2.408994);
  EXPECT_NEAR(e.grad_eta, -0.166217, 1e-5 * 0.166217);
  EXPECT_NEAR(e.kl_mean, 0.1 + 0.166217, 1e-5);
}

TEST(TemperatureEStepTest, WeightRowsAreSoftmaxesSummingToOne) {
  std::mt19937_64 rng(11);
  const Eigen::ArrayXXd q = Uniform(rng, 6, 9, -4, 4);
  const EStepResult e = TemperatureEStep(q, 0.7, 0.1);
  for (Eigen::Index b = 0; b < q.rows(); ++b) {
    EXPECT_NEAR(e.weights.row(b).sum(), 1.0, 1e-14);
    const double z = (q.row(b) / 0.7).exp().sum();
    for (Eigen::Index j = 0; j < q.cols(); ++j) {
      EXPECT_NEAR(e.weights(b, j), std::exp(q(b, j) / 0.7) / z, 1e-14);
    }
  }
  EXPECT_TRUE(((e.weights - RowSoftmax(q / 0.7)).abs() < 1e-15).all());
}

TEST(TemperatureEStepTest, GradEtaMatchesCentralFiniteDifferenceOfLoss) {
  std::mt19937_64 rng(12);
  for (double eta : {0.05, 0.3, 1.0, 4.0}) {
    const Eigen::ArrayXXd q = Uniform(rng, 5, 16, -3, 3);
    const double epsilon = 0.1;
    const EStepResult e = TemperatureEStep(q, eta, epsilon);
    const double fd =
        CentralDifference([&](double x) { return TemperatureEStep(q, x, epsilon).loss; }, eta);
    EXPECT_LT(RelativeError(fd, e.grad_eta), 1e-6)
        << "eta " << eta << ": fd " << fd << " analytic " << e.grad_eta;
  }
}

TEST(TemperatureEStepTest, GradEtaIsEpsilonMinusMeanKlToUniform) {
  std::mt19937_64 rng(13);
  const Eigen::ArrayXXd q = Uniform(rng, 4, 10, -2, 2);
  const EStepResult e = TemperatureEStep(q, 0.5, 0.2);
  double kl = 0.0;
  for (Eigen::Index b = 0; b < q.rows(); ++b) {
    for (Eigen::Index j = 0; j < q.cols(); ++j) {
      kl += e.weights(b, j) * std::log(e.weights(b, j) * q.cols());
    }
  }
  kl /= q.rows();
  EXPECT_NEAR(e.kl_mean, kl, 1e-13);
  EXPECT_NEAR(e.grad_eta, 0.2 - kl, 1e-13);
}

TEST(TemperatureEStepTest, ConstantQGivesUniformWeightsAndZeroKl) {
  const EStepResult e = TemperatureEStep(Eigen::ArrayXXd::Constant(3, 4, 2.5), 0.1, 0.1);
  EXPECT_TRUE(((e.weights - 0.25).abs() < 1e-15).all());
  EXPECT_EQ(e.kl_mean, 0.0);
  EXPECT_NEAR(e.loss, 0.1 * 0.1 + 2.5, 1e-13);  // eta eps + eta * (q / eta)
  EXPECT_EQ(e.grad_eta, 0.1);
}

TEST(TemperatureEStepTest, StableForLargeQ) {
  std::mt19937_64 rng(14);
  const Eigen::ArrayXXd small = Uniform(rng, 3, 8, -2, 2);
  const Eigen::ArrayXXd large = small + 1e4;
  for (double eta : {0.01, 1.0}) {
    const EStepResult a = TemperatureEStep(small, eta, 0.1);
    const EStepResult b = TemperatureEStep(large, eta, 0.1);
    ASSERT_TRUE(b.weights.isFinite().all());
    ASSERT_TRUE(std::isfinite(b.loss) && std::isfinite(b.grad_eta));
    // Shifting Q by c leaves the weights and the KL unchanged and adds c to the loss.
    EXPECT_TRUE(((a.weights - b.weights).abs() < 1e-9).all());
    EXPECT_NEAR(b.loss, a.loss + 1e4, 1e-8);
    EXPECT_NEAR(b.grad_eta, a.grad_eta, 1e-9);
  }
  const EStepResult c = TemperatureEStep(Eigen::ArrayXXd{{1e4, -1e4}}, 1e-3, 0.1);
  EXPECT_EQ(c.weights(0, 0), 1.0);
  EXPECT_EQ(c.weights(0, 1), 0.0);
  EXPECT_NEAR(c.kl_mean, std::log(2.0), 1e-12);
}

TEST(TemperatureEStepDeathTest, AbortsOnNonPositiveTemperature) {
  EXPECT_DEATH(TemperatureEStep(Eigen::ArrayXXd::Zero(1, 2), 0.0, 0.1), "eta \\(0\\)");
  EXPECT_DEATH(TemperatureEStep(Eigen::ArrayXXd::Zero(1, 0), 1.0, 0.1), "empty");
}

// ---------------------------------------------------------------------------------------------

TEST(CategoricalEStepTest, MatchesReferenceValues) {
  const Eigen::ArrayXXd w =
      CategoricalEStep(Eigen::ArrayXXd{{0.2, 0.6, 0.2}}, Eigen::ArrayXXd{{0.0, 1.0, -1.0}}, 0.5);
  EXPECT_NEAR(w(0, 0), 0.042914, 1e-6);
  EXPECT_NEAR(w(0, 1), 0.951278, 1e-6);
  EXPECT_NEAR(w(0, 2), 0.005808, 1e-6);
}

TEST(CategoricalEStepTest, UniformPriorGivesSoftmaxAndZeroPriorGivesZeroWeight) {
  std::mt19937_64 rng(21);
  const Eigen::ArrayXXd q = Uniform(rng, 4, 5, -3, 3);
  const Eigen::ArrayXXd uniform = Eigen::ArrayXXd::Constant(4, 5, 0.2);
  EXPECT_TRUE(((CategoricalEStep(uniform, q, 0.8) - RowSoftmax(q / 0.8)).abs() < 1e-15).all());

  Eigen::ArrayXXd prior = Uniform(rng, 4, 5, 0.1, 1.0);
  prior(2, 3) = 0.0;
  const Eigen::ArrayXXd w = CategoricalEStep(prior, q, 0.8);
  EXPECT_EQ(w(2, 3), 0.0);
  for (Eigen::Index b = 0; b < 4; ++b) EXPECT_NEAR(w.row(b).sum(), 1.0, 1e-14);
  // Unnormalised priors give the same result as normalised ones.
  const Eigen::ArrayXXd normalised = prior.colwise() / prior.rowwise().sum();
  EXPECT_TRUE(((CategoricalEStep(normalised, q, 0.8) - w).abs() < 1e-14).all());
}

TEST(CategoricalEStepTest, StableForLargeQ) {
  const Eigen::ArrayXXd w =
      CategoricalEStep(Eigen::ArrayXXd{{0.5, 0.5}}, Eigen::ArrayXXd{{1e4, 1e4 - 0.5}}, 0.5);
  ASSERT_TRUE(w.isFinite().all());
  EXPECT_NEAR(w(0, 0), 1.0 / (1.0 + std::exp(-1.0)), 1e-12);
}

TEST(CategoricalEStepDeathTest, AbortsOnShapeMismatch) {
  EXPECT_DEATH(CategoricalEStep(Eigen::ArrayXXd::Zero(1, 3), Eigen::ArrayXXd::Zero(1, 2), 1.0),
               "prior is 1x3 but q is 1x2");
}

// ---------------------------------------------------------------------------------------------

TEST(DecoupledGaussianKlTest, MatchesReferenceValues) {
  const Eigen::ArrayXXd mu_t{{0.0}}, sigma_t{{1.0}};
  const KlWithGradient mean = DecoupledGaussianMeanKl(mu_t, sigma_t, Eigen::ArrayXXd{{0.1}});
  const KlWithGradient stddev = DecoupledGaussianStdKl(sigma_t, Eigen::ArrayXXd{{1.2}});
  EXPECT_NEAR(mean.value(0, 0), 0.005, 1e-5 * 0.005);
  EXPECT_NEAR(stddev.value(0, 0), 0.029544, 1e-5 * 0.029544);
}

TEST(DecoupledGaussianKlTest, ZeroWithZeroGradientAtTheTarget) {
  const Eigen::ArrayXXd mu{{0.3, -1.0}}, sigma{{0.5, 2.0}};
  const KlWithGradient mean = DecoupledGaussianMeanKl(mu, sigma, mu);
  const KlWithGradient stddev = DecoupledGaussianStdKl(sigma, sigma);
  EXPECT_TRUE((mean.value == 0.0).all() && (mean.grad == 0.0).all());
  EXPECT_TRUE((stddev.value.abs() < 1e-15).all() && (stddev.grad.abs() < 1e-15).all());
}

TEST(DecoupledGaussianKlTest, GradientsMatchCentralFiniteDifferences) {
  std::mt19937_64 rng(31);
  const Eigen::ArrayXXd mu_t = Uniform(rng, 4, 3, -1, 1);
  const Eigen::ArrayXXd sigma_t = Uniform(rng, 4, 3, 0.2, 2);
  const Eigen::ArrayXXd mu = mu_t + Uniform(rng, 4, 3, 0.1, 1);
  Eigen::ArrayXXd sigma = sigma_t * Uniform(rng, 4, 3, 1.2, 2);
  sigma.row(0) = sigma_t.row(0) * 0.6;  // also below the target
  ExpectGradientMatchesFiniteDifferences(
      mu, DecoupledGaussianMeanKl(mu_t, sigma_t, mu).grad, false,
      [&](const Eigen::ArrayXXd& p) { return DecoupledGaussianMeanKl(mu_t, sigma_t, p).value; });
  ExpectGradientMatchesFiniteDifferences(
      sigma, DecoupledGaussianStdKl(sigma_t, sigma).grad, false,
      [&](const Eigen::ArrayXXd& p) { return DecoupledGaussianStdKl(sigma_t, p).value; });
}

TEST(DecoupledGaussianKlTest, SumsToTheFullGaussianKlWhenOnlyOneParameterMoves) {
  // KL(N(mu_t, s_t) || N(mu, s)) = log(s / s_t) + (s_t^2 + (mu_t - mu)^2) / (2 s^2) - 1/2.
  const double mu_t = 0.2, s_t = 0.7, mu = -0.4, s = 0.9;
  const auto full = [](double m1, double s1, double m2, double s2) {
    return std::log(s2 / s1) + (s1 * s1 + (m1 - m2) * (m1 - m2)) / (2 * s2 * s2) - 0.5;
  };
  EXPECT_NEAR(DecoupledGaussianMeanKl(Eigen::ArrayXXd{{mu_t}}, Eigen::ArrayXXd{{s_t}},
                                      Eigen::ArrayXXd{{mu}})
                  .value(0, 0),
              full(mu_t, s_t, mu, s_t), 1e-15);
  EXPECT_NEAR(DecoupledGaussianStdKl(Eigen::ArrayXXd{{s_t}}, Eigen::ArrayXXd{{s}}).value(0, 0),
              full(mu_t, s_t, mu_t, s), 1e-15);
}

// ---------------------------------------------------------------------------------------------

TEST(CategoricalKlTest, ValueMatchesTheDirectFormulaAndIsZeroAtTheTarget) {
  std::mt19937_64 rng(41);
  const Eigen::ArrayXXd logits = Uniform(rng, 3, 4, -2, 2);
  Eigen::ArrayXXd p = RowSoftmax(Uniform(rng, 3, 4, -2, 2));
  p.row(1) << 0.5, 0.0, 0.5, 0.0;  // zeros contribute 0 log 0 = 0
  const KlWithGradient kl = CategoricalKlFromLogits(p, logits);
  ASSERT_EQ(kl.value.rows(), 3);
  ASSERT_EQ(kl.value.cols(), 1);
  const Eigen::ArrayXXd q = RowSoftmax(logits);
  for (Eigen::Index b = 0; b < 3; ++b) {
    double expected = 0.0;
    for (Eigen::Index k = 0; k < 4; ++k) {
      if (p(b, k) > 0) expected += p(b, k) * std::log(p(b, k) / q(b, k));
    }
    EXPECT_NEAR(kl.value(b, 0), expected, 1e-14);
  }
  const KlWithGradient same = CategoricalKlFromLogits(q, logits);
  EXPECT_TRUE((same.value.abs() < 1e-15).all());
  EXPECT_TRUE((same.grad.abs() < 1e-15).all());
}

TEST(CategoricalKlTest, GradientMatchesCentralFiniteDifferences) {
  std::mt19937_64 rng(42);
  const Eigen::ArrayXXd logits = Uniform(rng, 3, 5, -2, 2);
  const Eigen::ArrayXXd p = RowSoftmax(Uniform(rng, 3, 5, -2, 2));
  const KlWithGradient kl = CategoricalKlFromLogits(p, logits);
  EXPECT_TRUE(((kl.grad - (RowSoftmax(logits) - p)).abs() < 1e-15).all());
  ExpectGradientMatchesFiniteDifferences(logits, kl.grad, true, [&](const Eigen::ArrayXXd& l) {
    return CategoricalKlFromLogits(p, l).value;
  });
}

TEST(CategoricalKlTest, StableForLargeLogits) {
  const KlWithGradient kl =
      CategoricalKlFromLogits(Eigen::ArrayXXd{{0.5, 0.5}}, Eigen::ArrayXXd{{1e4, 1e4}});
  EXPECT_NEAR(kl.value(0, 0), 0.0, 1e-15);
  EXPECT_TRUE(kl.grad.isFinite().all());
}

TEST(RowLogSumExpTest, IsStableAndHandlesRowsOfMinusInfinity) {
  const Eigen::ArrayXXd x{{1e4, 1e4}, {-INFINITY, -INFINITY}, {0.0, std::log(3.0)}};
  const Eigen::ArrayXd lse = RowLogSumExp(x);
  EXPECT_NEAR(lse(0), 1e4 + std::log(2.0), 1e-10);
  EXPECT_EQ(lse(1), -INFINITY);
  EXPECT_NEAR(lse(2), std::log(4.0), 1e-15);
}

// ---------------------------------------------------------------------------------------------

TEST(SoftplusTest, IsStableAndInvertible) {
  EXPECT_NEAR(Softplus(0.0), std::log(2.0), 1e-15);
  EXPECT_EQ(Softplus(1000.0), 1000.0);
  EXPECT_GT(Softplus(-700.0), 0.0);
  EXPECT_EQ(Sigmoid(-1000.0), 0.0);
  EXPECT_EQ(Sigmoid(1000.0), 1.0);
  for (double y : {1e-6, 0.01, 1.0, 10.0, 100.0, 1e4}) {
    EXPECT_LT(RelativeError(Softplus(InverseSoftplus(y)), y), 1e-12) << y;
  }
  for (double x : {-30.0, -2.0, 0.0, 0.5, 30.0}) {
    EXPECT_LT(RelativeError(CentralDifference(Softplus, x), Sigmoid(x)), 1e-6) << x;
  }
}

TEST(SoftplusDualTest, StartsAtTheInitialValueAndStaysAboveTheMinimum) {
  SoftplusDual eta(1.0);
  EXPECT_NEAR(eta.value(), 1.0, 1e-14);
  EXPECT_EQ(eta.min_value(), 1e-8);
  SoftplusDual alpha(0.5, 0.1);
  EXPECT_NEAR(alpha.value(), 0.5, 1e-14);
  alpha.set_raw(-1000.0);
  EXPECT_EQ(alpha.value(), 0.1);
  EXPECT_GT(alpha.value(), 0.0);
}

TEST(SoftplusDualTest, RawGradientMatchesCentralFiniteDifference) {
  // L(value) = value^2 / 2 + 3 value: dL/dvalue = value + 3.
  for (double initial : {1e-3, 0.2, 1.0, 20.0}) {
    SoftplusDual dual(initial, 1e-4);
    const auto loss_of_raw = [&](double raw) {
      SoftplusDual d = dual;
      d.set_raw(raw);
      return 0.5 * d.value() * d.value() + 3.0 * d.value();
    };
    const double fd = CentralDifference(loss_of_raw, dual.raw());
    const double an = dual.RawGradient(dual.value() + 3.0);
    EXPECT_LT(RelativeError(fd, an), 1e-6) << initial;
  }
}

TEST(SoftplusDualTest, CreateRejectsBadValuesNamingThem) {
  auto bad = SoftplusDual::Create(0.0, 1e-8);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("initial_value (0)"));
  auto negative_min = SoftplusDual::Create(1.0, -1.0);
  ASSERT_FALSE(negative_min.ok());
  EXPECT_THAT(negative_min.status().message(), HasSubstr("min_value (-1)"));
  auto good = SoftplusDual::Create(2.0);
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_NEAR(good->value(), 2.0, 1e-14);
}

TEST(SoftplusDualDeathTest, ConstructorAbortsOnBadValues) {
  EXPECT_DEATH(SoftplusDual(-1.0), "initial_value \\(-1\\)");
}

TEST(MultiplierLossTest, GradientIsEpsilonMinusKl) {
  EXPECT_DOUBLE_EQ(MultiplierLoss(2.0, 0.1, 0.3), 2.0 * (0.1 - 0.3));
  EXPECT_DOUBLE_EQ(MultiplierLossGradient(0.1, 0.3), 0.1 - 0.3);
  const double fd =
      CentralDifference([](double alpha) { return MultiplierLoss(alpha, 0.1, 0.3); }, 2.0);
  EXPECT_LT(RelativeError(fd, MultiplierLossGradient(0.1, 0.3)), 1e-9);
}

TEST(MultiplierLossTest, AdamOnRawValuesRaisesAMultiplierWhileItsConstraintIsViolated) {
  // The caller's pattern: raw values in a std::vector<double>, stepped by AdamT<double>.
  SoftplusDual alpha(1.0), eta(1.0);
  auto adam = AdamT<double>::Create(2, {.learning_rate = 0.01});
  ASSERT_TRUE(adam.ok()) << adam.status();
  const double epsilon = 0.1;
  for (int step = 0; step < 50; ++step) {
    std::vector<double> raw = {alpha.raw(), eta.raw()};
    const std::vector<double> grad = {
        alpha.RawGradient(MultiplierLossGradient(epsilon, /*kl=*/0.5)),  // violated
        eta.RawGradient(MultiplierLossGradient(epsilon, /*kl=*/0.01)),   // slack
    };
    ASSERT_TRUE(adam->Step(absl::MakeSpan(raw), grad).ok());
    alpha.set_raw(raw[0]);
    eta.set_raw(raw[1]);
  }
  EXPECT_GT(alpha.value(), 1.2);
  EXPECT_LT(eta.value(), 0.8);
}

}  // namespace
}  // namespace rpl::learner
