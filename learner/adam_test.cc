#include "learner/adam.h"

#include <cmath>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;

AdamT<double> MakeAdam(int64_t n, double lr) {
  AdamOptions options;
  options.learning_rate = lr;
  auto adam = AdamT<double>::Create(n, options);
  EXPECT_TRUE(adam.ok()) << adam.status();
  return *std::move(adam);
}

TEST(AdamTest, FirstStepMovesEachParameterByTheLearningRateAgainstTheGradientSign) {
  AdamT<double> adam = MakeAdam(2, 0.1);
  std::vector<double> p = {1.0, -2.0};
  ASSERT_TRUE(adam.Step(absl::MakeSpan(p), std::vector<double>{0.5, -1.0}).ok());
  // m = 0.1 g, v = 0.001 g^2; m_hat = g, v_hat = g^2: step = lr * g / (|g| + 1e-8).
  EXPECT_NEAR(p[0], 1.0 - 0.1 * 0.5 / (0.5 + 1e-8), 1e-15);
  EXPECT_NEAR(p[1], -2.0 + 0.1 * 1.0 / (1.0 + 1e-8), 1e-15);
  EXPECT_NEAR(p[0], 0.900000002, 1e-12);
  EXPECT_NEAR(p[1], -1.900000001, 1e-12);
  EXPECT_EQ(adam.step_count(), 1);
}

TEST(AdamTest, SecondStepMatchesHandComputedBiasCorrectedMoments) {
  AdamT<double> adam = MakeAdam(2, 0.1);
  std::vector<double> p = {1.0, -2.0};
  ASSERT_TRUE(adam.Step(absl::MakeSpan(p), std::vector<double>{0.5, -1.0}).ok());
  ASSERT_TRUE(adam.Step(absl::MakeSpan(p), std::vector<double>{0.1, 0.3}).ok());
  // m = 0.9 * [0.05, -0.1] + 0.1 * [0.1, 0.3] = [0.055, -0.06]
  // v = 0.999 * [0.00025, 0.001] + 0.001 * [0.01, 0.09] = [0.00025975, 0.001089]
  // m_hat = m / 0.19, v_hat = v / 0.001999.
  const double m_hat0 = 0.055 / 0.19, v_hat0 = 0.00025975 / 0.001999;
  const double m_hat1 = -0.06 / 0.19, v_hat1 = 0.001089 / 0.001999;
  EXPECT_NEAR(p[0], 0.900000002 - 0.1 * m_hat0 / (std::sqrt(v_hat0) + 1e-8), 1e-12);
  EXPECT_NEAR(p[1], -1.900000001 - 0.1 * m_hat1 / (std::sqrt(v_hat1) + 1e-8), 1e-12);
  EXPECT_NEAR(p[0], 0.8196959063846518, 1e-12);
  EXPECT_NEAR(p[1], -1.8572151424292265, 1e-12);
  const AdamStateT<double> state = adam.ExportState();
  EXPECT_EQ(state.step, 2);
  EXPECT_NEAR(state.m[0], 0.055, 1e-15);
  EXPECT_NEAR(state.m[1], -0.06, 1e-15);
  EXPECT_NEAR(state.v[0], 0.00025975, 1e-15);
  EXPECT_NEAR(state.v[1], 0.001089, 1e-15);
}

TEST(AdamTest, MinimisesAQuadraticToNearItsOptimum) {
  // f(x) = 0.5 * sum_i a_i (x_i - c_i)^2 with curvatures spread over two decades.
  const std::vector<double> a = {0.1, 1.0, 10.0, 3.0};
  const std::vector<double> c = {1.0, -2.0, 0.5, 3.0};
  auto adam = AdamT<float>::Create(4, {.learning_rate = 0.01});
  ASSERT_TRUE(adam.ok());
  std::vector<float> x(4, 0.0f), g(4);
  for (int step = 0; step < 5000; ++step) {
    for (int i = 0; i < 4; ++i) g[i] = static_cast<float>(a[i] * (x[i] - c[i]));
    ASSERT_TRUE(adam->Step(absl::MakeSpan(x), g).ok());
  }
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(x[i], c[i], 2e-2) << i;
}

TEST(AdamTest, StepsAnMlpWithItsAccumulatedGradients) {
  auto net = policy::Mlp::Create({2, 3, 1}, {.seed = 1});
  ASSERT_TRUE(net.ok());
  auto adam = Adam::Create(net->num_parameters(), {.learning_rate = 0.01});
  ASSERT_TRUE(adam.ok());
  const policy::Mlp::Matrix x = policy::Mlp::Matrix::Random(2, 8);
  const policy::Mlp::Matrix target = policy::Mlp::Matrix::Constant(1, 8, 2.0f);
  auto loss = [&] { return 0.5f * (net->Predict(x) - target).squaredNorm(); };
  const float before = loss();
  for (int i = 0; i < 200; ++i) {
    net->ZeroGradients();
    net->Backward(net->Forward(x) - target);
    ASSERT_TRUE(adam->Step(&*net).ok());
  }
  EXPECT_LT(loss(), 0.1f * before);
}

TEST(AdamTest, RejectsMismatchedSizesAndNonFiniteGradientsWithoutChangingState) {
  AdamT<double> adam = MakeAdam(2, 0.1);
  std::vector<double> p = {1.0, 2.0};
  absl::Status s = adam.Step(absl::MakeSpan(p), std::vector<double>{1.0});
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("optimiser has 2 parameters, got 2 parameters and 1"));
  s = adam.Step(absl::MakeSpan(p), std::vector<double>{1.0, std::nan("")});
  EXPECT_THAT(s.message(), HasSubstr("non-finite gradient"));
  EXPECT_EQ(adam.step_count(), 0);
  EXPECT_EQ(p, (std::vector<double>{1.0, 2.0}));
}

TEST(AdamTest, OptionsValidationNamesTheField) {
  EXPECT_THAT(AdamOptions{.learning_rate = 0}.Validate().message(), HasSubstr("learning_rate (0)"));
  EXPECT_THAT(AdamOptions{.beta1 = 1.0}.Validate().message(), HasSubstr("beta1 (1)"));
  EXPECT_THAT(AdamOptions{.beta2 = -0.5}.Validate().message(), HasSubstr("beta2 (-0.5)"));
  EXPECT_THAT(AdamOptions{.epsilon = 0}.Validate().message(), HasSubstr("epsilon (0)"));
  EXPECT_TRUE(AdamOptions().Validate().ok());
  EXPECT_FALSE(Adam::Create(3, {.learning_rate = -1}).ok());
  EXPECT_FALSE(Adam::Create(-1).ok());
}

TEST(AdamTest, ExportedStateResumesBitIdentically) {
  AdamT<double> a = MakeAdam(3, 0.05);
  std::vector<double> pa = {0.1, 0.2, 0.3};
  const std::vector<double> g1 = {1.0, -0.5, 0.25}, g2 = {-0.3, 0.7, 0.1};
  ASSERT_TRUE(a.Step(absl::MakeSpan(pa), g1).ok());

  AdamT<double> b = MakeAdam(3, 0.05);
  ASSERT_TRUE(b.ImportState(a.ExportState()).ok());
  std::vector<double> pb = pa;
  ASSERT_TRUE(a.Step(absl::MakeSpan(pa), g2).ok());
  ASSERT_TRUE(b.Step(absl::MakeSpan(pb), g2).ok());
  EXPECT_EQ(pa, pb);
  EXPECT_EQ(b.step_count(), 2);
}

TEST(AdamTest, ImportStateRejectsAnInconsistentState) {
  AdamT<double> adam = MakeAdam(2, 0.1);
  EXPECT_THAT(adam.ImportState({1, {0.0}, {0.0, 0.0}}).message(), HasSubstr("m of 1"));
  EXPECT_THAT(adam.ImportState({-1, {0.0, 0.0}, {0.0, 0.0}}).message(), HasSubstr("step (-1)"));
  EXPECT_THAT(adam.ImportState({1, {0.0, 0.0}, {0.0, -1.0}}).message(),
              HasSubstr("v non-negative"));
  EXPECT_EQ(adam.step_count(), 0);
}

TEST(ClipByGlobalNormTest, ScalesLargeGradientsToTheMaxNormAndReturnsTheOriginalNorm) {
  std::vector<float> g = {3.0f, 4.0f};
  EXPECT_DOUBLE_EQ(ClipByGlobalNorm(g, 1.0), 5.0);
  EXPECT_FLOAT_EQ(g[0], 0.6f);
  EXPECT_FLOAT_EQ(g[1], 0.8f);
  std::vector<double> big(100, 1.0);  // norm 10
  EXPECT_DOUBLE_EQ(ClipByGlobalNorm(big, 2.5), 10.0);
  double norm_sq = 0;
  for (double v : big) norm_sq += v * v;
  EXPECT_NEAR(std::sqrt(norm_sq), 2.5, 1e-12);
}

TEST(ClipByGlobalNormTest, LeavesGradientsWithinTheBoundUntouched) {
  std::vector<double> g = {0.3, 0.4};
  EXPECT_DOUBLE_EQ(ClipByGlobalNorm(g, 1.0), 0.5);
  EXPECT_EQ(g, (std::vector<double>{0.3, 0.4}));
  std::vector<double> exact = {3.0, 4.0};
  EXPECT_DOUBLE_EQ(ClipByGlobalNorm(exact, 5.0), 5.0);
  EXPECT_EQ(exact, (std::vector<double>{3.0, 4.0}));
}

TEST(ClipByGlobalNormTest, NonPositiveMaxNormDisablesClippingAndNanIsReported) {
  std::vector<double> g = {30.0, 40.0};
  EXPECT_DOUBLE_EQ(ClipByGlobalNorm(g, 0.0), 50.0);
  EXPECT_EQ(g, (std::vector<double>{30.0, 40.0}));
  std::vector<float> bad = {1.0f, std::nanf("")};
  EXPECT_TRUE(std::isnan(ClipByGlobalNorm(bad, 1.0)));
  EXPECT_EQ(bad[0], 1.0f);
}

}  // namespace
}  // namespace rpl::learner
