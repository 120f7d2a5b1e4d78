#include "learner/retrace.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "absl/status/status.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;

// The two-sequence, T = 3 reference of the design document (DESIGN.md, "Reference values for
// tests"), copied here.
struct Reference {
  Eigen::ArrayXXd q_tm1{{1.1, 1.1, 3.1}, {3.1, 9.5, -2.1}};
  Eigen::ArrayXXd q_t{{0.2, 2.2}, {1.2, -1.2}};
  Eigen::ArrayXXd v_t{{-0.08, 0.84000003, -2.625}, {1.2, -1.9, 1.3499999}};
  Eigen::ArrayXXd r{{-1.3, -1.3, 2.3}, {1.3, 5.3, -3.3}};
  Eigen::ArrayXXd d{{0.0, 0.89, 0.85}, {0.88, 1.0, 0.83}};
  Eigen::ArrayXXd log_rho{{-0.4054651, 1.0986122}, {-1.2039728, -1.0986123}};
};

void ExpectAllNearRelative(const Eigen::ArrayXXd& actual, const Eigen::ArrayXXd& expected,
                           double rtol) {
  ASSERT_EQ(actual.rows(), expected.rows());
  ASSERT_EQ(actual.cols(), expected.cols());
  for (Eigen::Index i = 0; i < actual.rows(); ++i) {
    for (Eigen::Index j = 0; j < actual.cols(); ++j) {
      EXPECT_NEAR(actual(i, j), expected(i, j), rtol * std::abs(expected(i, j)))
          << "at (" << i << ", " << j << ")";
    }
  }
}

Eigen::ArrayXXd Uniform(std::mt19937_64& rng, Eigen::Index rows, Eigen::Index cols, double lo,
                        double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  Eigen::ArrayXXd a(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) a(i, j) = u(rng);
  }
  return a;
}

TEST(RetraceTargetsTest, MatchesReferenceLossWithConstantLambda) {
  const Reference ref;
  auto g = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho, 0.9);
  ASSERT_TRUE(g.ok()) << g.status();
  auto loss = RetraceLoss(ref.q_tm1, *g);
  ASSERT_TRUE(loss.ok()) << loss.status();
  const Eigen::ArrayXXd expected{{2.88, 5.643226, 4.594238}, {0.04236919, 20.44066, 0.003160141}};
  ExpectAllNearRelative(loss->loss, expected, 1e-5);
}

TEST(RetraceTargetsTest, MatchesReferenceLossWithPerStepLambda) {
  const Reference ref;
  // lambda = 0.9 at step 1 and 0 at step 2 (a terminal), for both sequences.
  const Eigen::ArrayXXd lambda{{0.9, 0.0}, {0.9, 0.0}};
  auto g = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho, lambda);
  ASSERT_TRUE(g.ok()) << g.status();
  auto loss = RetraceLoss(ref.q_tm1, *g);
  ASSERT_TRUE(loss.ok()) << loss.status();
  const Eigen::ArrayXXd expected{{2.88, 1.365213, 4.594238}, {0.02448239, 18.605, 0.003160141}};
  ExpectAllNearRelative(loss->loss, expected, 1e-5);
}

TEST(RetraceTargetsTest, ScalarLambdaEqualsBroadcastAndFullArrays) {
  const Reference ref;
  auto scalar = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho, 0.7);
  auto one_by_one = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho,
                                   Eigen::ArrayXXd::Constant(1, 1, 0.7));
  auto full = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho,
                             Eigen::ArrayXXd::Constant(2, 2, 0.7));
  ASSERT_TRUE(scalar.ok() && one_by_one.ok() && full.ok());
  EXPECT_TRUE((*scalar == *one_by_one).all());
  EXPECT_TRUE((*scalar == *full).all());
}

TEST(RetraceTargetsTest, ZeroLambdaReducesToOneStepTdTargets) {
  std::mt19937_64 rng(1);
  const int b = 4, t = 6;
  const Eigen::ArrayXXd q_t = Uniform(rng, b, t - 1, -5, 5);
  const Eigen::ArrayXXd v_t = Uniform(rng, b, t, -5, 5);
  const Eigen::ArrayXXd r = Uniform(rng, b, t, -2, 2);
  const Eigen::ArrayXXd d = Uniform(rng, b, t, 0, 1);
  const Eigen::ArrayXXd log_rho = Uniform(rng, b, t - 1, -3, 3);
  auto g = RetraceTargets(q_t, v_t, r, d, log_rho, 0.0);
  ASSERT_TRUE(g.ok()) << g.status();
  const Eigen::ArrayXXd td = r + d * v_t;
  for (int i = 0; i < b; ++i) {
    for (int j = 0; j < t; ++j) EXPECT_NEAR((*g)(i, j), td(i, j), 1e-12);
  }
}

TEST(RetraceTargetsTest, OnPolicyWithLambdaOneAndVEqualQReducesToDiscountedNStepReturn) {
  std::mt19937_64 rng(2);
  const int b = 3, t = 7;
  const Eigen::ArrayXXd q_t = Uniform(rng, b, t - 1, -5, 5);
  Eigen::ArrayXXd v_t(b, t);
  v_t.leftCols(t - 1) = q_t;  // V_j = Q_j at steps 1..T-1
  v_t.col(t - 1) = Uniform(rng, b, 1, -5, 5);
  const Eigen::ArrayXXd r = Uniform(rng, b, t, -2, 2);
  Eigen::ArrayXXd d = Uniform(rng, b, t, 0.5, 1);
  d(1, 3) = 0.0;  // a terminal inside a sequence
  const Eigen::ArrayXXd log_rho = Eigen::ArrayXXd::Zero(b, t - 1);
  auto g = RetraceTargets(q_t, v_t, r, d, log_rho, 1.0);
  ASSERT_TRUE(g.ok()) << g.status();
  for (int s = 0; s < b; ++s) {
    for (int i = 0; i < t; ++i) {
      // sum_{k=i}^{T-1} (prod_{l=i}^{k-1} d_l) r_k + (prod_{l=i}^{T-1} d_l) V_T.
      double expected = 0.0, discount = 1.0;
      for (int k = i; k < t; ++k) {
        expected += discount * r(s, k);
        discount *= d(s, k);
      }
      expected += discount * v_t(s, t - 1);
      EXPECT_NEAR((*g)(s, i), expected, 1e-12) << "sequence " << s << " step " << i;
    }
  }
}

TEST(RetraceTargetsTest, SingleStepSequenceBootstrapsFromTheLastValue) {
  const Eigen::ArrayXXd empty(2, 0);
  const Eigen::ArrayXXd v_t{{2.0}, {-1.0}}, r{{1.0}, {0.5}}, d{{0.9}, {0.0}};
  auto g = RetraceTargets(empty, v_t, r, d, empty, 0.9);
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_DOUBLE_EQ((*g)(0, 0), 1.0 + 0.9 * 2.0);
  EXPECT_DOUBLE_EQ((*g)(1, 0), 0.5);
}

TEST(RetraceTargetsTest, TruncatesImportanceWeightsAtOne) {
  const Eigen::ArrayXXd q_t{{1.0}}, v_t{{2.0, 3.0}}, r{{0.0, 0.0}}, d{{1.0, 1.0}};
  // rho = e^50 is truncated to c = lambda; rho = 0 (log -inf) cuts the trace.
  auto big = RetraceTargets(q_t, v_t, r, d, Eigen::ArrayXXd::Constant(1, 1, 50.0), 0.5);
  auto zero = RetraceTargets(q_t, v_t, r, d, Eigen::ArrayXXd::Constant(1, 1, -INFINITY), 0.5);
  ASSERT_TRUE(big.ok() && zero.ok());
  // G_1 = 3; G_0 = V_1 + c (G_1 - Q_1) = 2 + c * 2.
  EXPECT_DOUBLE_EQ((*big)(0, 0), 3.0);
  EXPECT_DOUBLE_EQ((*zero)(0, 0), 2.0);
  const Eigen::ArrayXXd c =
      RetraceTraceCoefficients(Eigen::ArrayXXd{{50.0, -0.5}}, Eigen::ArrayXXd::Constant(1, 1, 0.5));
  EXPECT_DOUBLE_EQ(c(0, 0), 0.5);
  EXPECT_DOUBLE_EQ(c(0, 1), 0.5 * std::exp(-0.5));
}

// Steps the source drove alone store policy::kDeterministicLogProb as their behaviour
// log-probability (policy/acting.h): the trace is cut there and each target is r + d V'.
TEST(RetraceTargetsTest, DeterministicStepsCutTheTraceToOneStepTargets) {
  Reference ref;
  const double stored = 1e30;  // policy::kDeterministicLogProb
  Eigen::ArrayXXd log_pi{{-0.3, -1.2}, {0.4, -2.0}};
  Eigen::ArrayXXd log_rho = log_pi - stored;
  auto g = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, log_rho, 0.9);
  ASSERT_TRUE(g.ok()) << g.status();
  for (int b = 0; b < 2; ++b) {
    for (int t = 0; t < 3; ++t) {
      EXPECT_NEAR((*g)(b, t), ref.r(b, t) + ref.d(b, t) * ref.v_t(b, t), 1e-12) << b << "," << t;
    }
  }
  EXPECT_TRUE((RetraceTraceCoefficients(log_rho, Eigen::ArrayXXd::Constant(1, 1, 0.9)) == 0).all());
}

TEST(RetraceTargetsTest, RejectsMismatchedShapesNamingTheArgument) {
  const Reference ref;
  const Eigen::ArrayXXd wrong = Eigen::ArrayXXd::Zero(2, 4);
  struct Case {
    const char* name;
    absl::StatusOr<Eigen::ArrayXXd> result;
  };
  const Case cases[] = {
      {"q_t", RetraceTargets(wrong, ref.v_t, ref.r, ref.d, ref.log_rho, 0.9)},
      {"v_t", RetraceTargets(ref.q_t, wrong, ref.r, ref.d, ref.log_rho, 0.9)},
      {"d", RetraceTargets(ref.q_t, ref.v_t, ref.r, wrong, ref.log_rho, 0.9)},
      {"log_rho", RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, wrong, 0.9)},
      {"lambda", RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho, wrong)},
  };
  for (const Case& c : cases) {
    ASSERT_FALSE(c.result.ok()) << c.name;
    EXPECT_EQ(c.result.status().code(), absl::StatusCode::kInvalidArgument) << c.name;
    EXPECT_THAT(c.result.status().message(), HasSubstr(std::string(c.name) + " is 2x4"));
  }
}

TEST(RetraceTargetsTest, RejectsLambdaOutsideTheUnitIntervalAndEmptySequences) {
  const Reference ref;
  for (double lambda : {-0.1, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    auto g = RetraceTargets(ref.q_t, ref.v_t, ref.r, ref.d, ref.log_rho, lambda);
    ASSERT_FALSE(g.ok()) << lambda;
    EXPECT_THAT(g.status().message(), HasSubstr("lambda must lie in [0, 1]"));
  }
  const Eigen::ArrayXXd none(2, 0);
  auto g = RetraceTargets(none, none, none, none, none, 0.9);
  ASSERT_FALSE(g.ok());
  EXPECT_THAT(g.status().message(), HasSubstr("T >= 1"));
}

TEST(RetraceLossTest, IsHalfSquaredErrorWithGradientMatchingFiniteDifferences) {
  std::mt19937_64 rng(3);
  const Eigen::ArrayXXd q = Uniform(rng, 3, 4, -3, 3);
  const Eigen::ArrayXXd g = Uniform(rng, 3, 4, -3, 3);
  auto loss = RetraceLoss(q, g);
  ASSERT_TRUE(loss.ok()) << loss.status();
  const double h = 1e-5;
  for (Eigen::Index i = 0; i < q.rows(); ++i) {
    for (Eigen::Index j = 0; j < q.cols(); ++j) {
      EXPECT_DOUBLE_EQ(loss->loss(i, j), 0.5 * (g(i, j) - q(i, j)) * (g(i, j) - q(i, j)));
      Eigen::ArrayXXd plus = q, minus = q;
      plus(i, j) += h;
      minus(i, j) -= h;
      const double fd =
          (RetraceLoss(plus, g)->loss(i, j) - RetraceLoss(minus, g)->loss(i, j)) / (2 * h);
      const double an = loss->grad_q_tm1(i, j);
      EXPECT_LT(std::abs(fd - an), 1e-6 * std::max(std::abs(an), std::abs(fd)));
    }
  }
}

TEST(RetraceLossTest, RejectsMismatchedShapes) {
  auto loss = RetraceLoss(Eigen::ArrayXXd::Zero(2, 3), Eigen::ArrayXXd::Zero(3, 2));
  ASSERT_FALSE(loss.ok());
  EXPECT_EQ(loss.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(loss.status().message(), HasSubstr("q_tm1 is 2x3 but targets is 3x2"));
}

}  // namespace
}  // namespace rpl::learner
