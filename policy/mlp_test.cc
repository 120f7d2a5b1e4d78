#include "policy/mlp.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

using ::testing::HasSubstr;
using MatrixD = MlpT<double>::Matrix;

MatrixD RandomMatrix(int rows, int cols, std::mt19937_64& rng, double scale = 1.0) {
  std::uniform_real_distribution<double> u(-scale, scale);
  MatrixD m(rows, cols);
  for (int j = 0; j < cols; ++j) {
    for (int i = 0; i < rows; ++i) m(i, j) = u(rng);
  }
  return m;
}

double RelativeError(double a, double b) {
  return std::abs(a - b) / std::max({std::abs(a), std::abs(b), 1e-6});
}

enum class LossKind { kSquaredError, kLinearFunctional };

// Compares the analytic gradient of every parameter and every input with central finite
// differences on a {5, 7, 6, 3} network with random (non-zero) parameters and a batch of 4.
void CheckGradients(Activation activation, LossKind kind, uint64_t seed) {
  SCOPED_TRACE(::testing::Message() << ActivationName(activation) << " seed " << seed
                                    << (kind == LossKind::kSquaredError ? " squared" : " linear"));
  MlpOptions options;
  options.activation = activation;
  options.seed = seed;
  auto created = MlpT<double>::Create({5, 7, 6, 3}, options);
  ASSERT_TRUE(created.ok()) << created.status();
  MlpT<double> net = *std::move(created);
  std::mt19937_64 rng(seed);
  std::vector<double> params(net.num_parameters());
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  for (double& p : params) p = u(rng);  // biases too, so their gradients are exercised
  ASSERT_TRUE(net.SetParameters(params).ok());

  const int batch = 4;
  const MatrixD x = RandomMatrix(5, batch, rng, 1.5);
  const MatrixD target = RandomMatrix(3, batch, rng);
  const MatrixD weights = RandomMatrix(3, batch, rng);
  auto loss = [&](const MatrixD& out) {
    return kind == LossKind::kSquaredError ? 0.5 * (out - target).squaredNorm()
                                           : (weights.array() * out.array()).sum();
  };

  net.ZeroGradients();
  const MatrixD out = net.Forward(x);
  const MatrixD grad_out = kind == LossKind::kSquaredError ? MatrixD(out - target) : weights;
  const MatrixD grad_x = net.Backward(grad_out);
  const std::vector<double> grad = net.Gradients();

  // Finite differences across a ReLU kink are meaningless: require every hidden
  // pre-activation to be far from 0 compared with the step.
  const double h = 1e-6;
  if (activation == Activation::kRelu) {
    for (int l = 0; l + 1 < net.num_layers(); ++l) {
      ASSERT_GT(net.cached_pre_activation(l).cwiseAbs().minCoeff(), 1e-3)
          << "pick another seed: a ReLU pre-activation of layer " << l << " is near its kink";
    }
  }

  for (size_t i = 0; i < params.size(); ++i) {
    std::vector<double> p = params;
    p[i] = params[i] + h;
    ASSERT_TRUE(net.SetParameters(p).ok());
    const double plus = loss(net.Predict(x));
    p[i] = params[i] - h;
    ASSERT_TRUE(net.SetParameters(p).ok());
    const double minus = loss(net.Predict(x));
    const double numeric = (plus - minus) / (2 * h);
    EXPECT_LT(RelativeError(grad[i], numeric), 1e-3)
        << "parameter " << i << ": analytic " << grad[i] << ", numeric " << numeric;
  }
  ASSERT_TRUE(net.SetParameters(params).ok());
  for (int j = 0; j < batch; ++j) {
    for (int i = 0; i < 5; ++i) {
      MatrixD xp = x;
      xp(i, j) += h;
      MatrixD xm = x;
      xm(i, j) -= h;
      const double numeric = (loss(net.Predict(xp)) - loss(net.Predict(xm))) / (2 * h);
      EXPECT_LT(RelativeError(grad_x(i, j), numeric), 1e-3)
          << "input (" << i << ", " << j << "): analytic " << grad_x(i, j) << ", numeric "
          << numeric;
    }
  }
}

TEST(MlpTest, EluGradientsOfSquaredErrorMatchFiniteDifferences) {
  CheckGradients(Activation::kElu, LossKind::kSquaredError, 1);
}

TEST(MlpTest, EluGradientsOfLinearFunctionalMatchFiniteDifferences) {
  CheckGradients(Activation::kElu, LossKind::kLinearFunctional, 2);
}

TEST(MlpTest, ReluGradientsOfSquaredErrorMatchFiniteDifferencesAwayFromKinks) {
  CheckGradients(Activation::kRelu, LossKind::kSquaredError, 3);
}

TEST(MlpTest, ReluGradientsOfLinearFunctionalMatchFiniteDifferencesAwayFromKinks) {
  CheckGradients(Activation::kRelu, LossKind::kLinearFunctional, 4);
}

TEST(MlpTest, TanhGradientsMatchFiniteDifferences) {
  CheckGradients(Activation::kTanh, LossKind::kSquaredError, 5);
  CheckGradients(Activation::kTanh, LossKind::kLinearFunctional, 6);
}

TEST(MlpTest, ForwardMatchesAHandComputedNetworkAndTheFlatLayout) {
  auto net = MlpT<double>::Create({2, 2, 1});
  ASSERT_TRUE(net.ok()) << net.status();
  // W0 = [[1, -1], [0.5, 2]] column-major, b0 = [0, -1], W1 = [[1, -2]], b1 = [0.5].
  ASSERT_TRUE(net->SetParameters({1, 0.5, -1, 2, 0, -1, 1, -2, 0.5}).ok());
  EXPECT_EQ(net->weights(0)(0, 1), -1);
  EXPECT_EQ(net->weights(0)(1, 0), 0.5);
  EXPECT_EQ(net->biases(0)(1), -1);
  MatrixD x(2, 2);
  x << 1, 3,  //
      2, -1;
  // Sample 0: z0 = [-1, 3.5], a = [0, 3.5], out = -7 + 0.5. Sample 1: z0 = [4, -1.5].
  const MatrixD out = net->Forward(x);
  ASSERT_EQ(out.rows(), 1);
  ASSERT_EQ(out.cols(), 2);
  EXPECT_DOUBLE_EQ(out(0, 0), -6.5);
  EXPECT_DOUBLE_EQ(out(0, 1), 4.5);
  EXPECT_EQ(net->Predict(x), out);
}

TEST(MlpTest, PredictEqualsForwardForAFloatNetworkOfTheActorSize) {
  MlpOptions options;
  options.seed = 11;
  options.init = WeightInit::kHeUniform;
  auto net = Mlp::Create({24, 256, 256, 256, 2}, options);
  ASSERT_TRUE(net.ok()) << net.status();
  EXPECT_EQ(net->num_parameters(), 24 * 256 + 256 + 2 * (256 * 256 + 256) + 256 * 2 + 2);
  const Mlp::Matrix x = Mlp::Matrix::Random(24, 64);
  const Mlp::Matrix forward = net->Forward(x);
  EXPECT_EQ(net->Predict(x), forward);
  EXPECT_GT(forward.cwiseAbs().maxCoeff(), 0.0f);
  const Mlp::Matrix grad_x = net->Backward(Mlp::Matrix::Ones(2, 64));
  EXPECT_EQ(grad_x.rows(), 24);
  EXPECT_EQ(grad_x.cols(), 64);
}

// PredictInto and the buffers that Backward keeps give the same numbers as fresh ones, for odd
// and even layer counts, every activation and batch sizes that change between calls.
TEST(MlpTest, ReusedBuffersGiveTheSameResults) {
  for (Activation act : {Activation::kRelu, Activation::kElu, Activation::kTanh}) {
    for (const std::vector<int64_t>& sizes :
         std::vector<std::vector<int64_t>>{{4, 3}, {4, 8, 3}, {4, 8, 6, 3}, {4, 8, 8, 8, 3}}) {
      SCOPED_TRACE(::testing::Message() << ActivationName(act) << " " << sizes.size() - 1
                                        << " layers");
      auto net = MlpT<double>::Create(sizes, {.activation = act, .seed = 21});
      ASSERT_TRUE(net.ok());
      std::mt19937_64 rng(4);
      MatrixD out, scratch;
      for (int cols : {5, 9, 5}) {
        const MatrixD x = RandomMatrix(4, cols, rng);
        const MatrixD g = RandomMatrix(3, cols, rng);
        net->PredictInto(x, &out, &scratch);
        EXPECT_EQ(out, net->Predict(x));
        net->ZeroGradients();
        net->Forward(x);
        const MatrixD grad_x = net->Backward(g);
        auto other = MlpT<double>::Create(sizes, {.activation = act, .seed = 21});  // new buffers
        ASSERT_TRUE(other.ok());
        other->Forward(x);
        EXPECT_EQ(grad_x, other->Backward(g));
        EXPECT_EQ(net->Gradients(), other->Gradients());
      }
    }
  }
}

TEST(MlpTest, BackwardAccumulatesUntilZeroGradients) {
  auto net = MlpT<double>::Create({3, 4, 2}, {.activation = Activation::kElu, .seed = 5});
  ASSERT_TRUE(net.ok());
  std::mt19937_64 rng(9);
  const MatrixD x = RandomMatrix(3, 5, rng);
  const MatrixD g = RandomMatrix(2, 5, rng);
  net->Forward(x);
  net->Backward(g);
  const std::vector<double> once = net->Gradients();
  net->Forward(x);
  net->Backward(g);
  const std::vector<double> twice = net->Gradients();
  for (size_t i = 0; i < once.size(); ++i) EXPECT_DOUBLE_EQ(twice[i], 2 * once[i]);
  net->ZeroGradients();
  for (double v : net->Gradients()) EXPECT_EQ(v, 0.0);
}

TEST(MlpTest, ZeroLastLayerGivesExactlyZeroOutput) {
  MlpOptions options;
  options.zero_last_layer = true;
  options.seed = 3;
  auto net = Mlp::Create({6, 32, 32, 2}, options);
  ASSERT_TRUE(net.ok());
  const Mlp::Matrix x = Mlp::Matrix::Random(6, 17) * 100.0f;
  EXPECT_TRUE((net->Predict(x).array() == 0.0f).all());
  EXPECT_TRUE((net->Forward(x).array() == 0.0f).all());
  // The hidden layers are still initialised, so the residual can learn.
  EXPECT_GT(net->weights(0).cwiseAbs().maxCoeff(), 0.0f);
}

TEST(MlpTest, SameSeedGivesIdenticalParametersAndDifferentSeedDiffers) {
  auto a = Mlp::Create({4, 16, 3}, {.seed = 42});
  auto b = Mlp::Create({4, 16, 3}, {.seed = 42});
  auto c = Mlp::Create({4, 16, 3}, {.seed = 43});
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_EQ(a->Parameters(), b->Parameters());
  EXPECT_NE(a->Parameters(), c->Parameters());
}

TEST(MlpTest, InitialisationHasZeroBiasesAndWeightsWithinTheSchemeLimit) {
  for (WeightInit init : {WeightInit::kGlorotUniform, WeightInit::kHeUniform}) {
    auto net = MlpT<double>::Create({10, 30, 5}, {.init = init, .seed = 1});
    ASSERT_TRUE(net.ok());
    for (int l = 0; l < net->num_layers(); ++l) {
      const double fan_in = net->layer_sizes()[l];
      const double fan_out = net->layer_sizes()[l + 1];
      const double limit = init == WeightInit::kHeUniform ? std::sqrt(6 / fan_in)
                                                          : std::sqrt(6 / (fan_in + fan_out));
      EXPECT_LE(net->weights(l).cwiseAbs().maxCoeff(), limit);
      EXPECT_GT(net->weights(l).cwiseAbs().maxCoeff(), 0.8 * limit);  // fills the range
      EXPECT_TRUE((net->biases(l).array() == 0.0).all());
    }
  }
}

TEST(MlpTest, ParametersRoundTripThroughAFlatVector) {
  auto a = Mlp::Create({3, 5, 2}, {.seed = 1});
  auto b = Mlp::Create({3, 5, 2}, {.seed = 2});
  ASSERT_TRUE(a.ok() && b.ok());
  const std::vector<float> p = a->Parameters();
  ASSERT_EQ(static_cast<int64_t>(p.size()), a->num_parameters());
  ASSERT_TRUE(b->SetParameters(p).ok());
  EXPECT_EQ(b->Parameters(), p);
}

TEST(MlpTest, SetParametersRejectsTheWrongCount) {
  auto net = Mlp::Create({3, 5, 2});
  ASSERT_TRUE(net.ok());
  const std::vector<float> before = net->Parameters();
  absl::Status s = net->SetParameters(std::vector<float>(7, 1.0f));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("got 7 values"));
  EXPECT_EQ(net->Parameters(), before);
}

TEST(MlpTest, CreateRejectsBadLayerSizes) {
  EXPECT_THAT(Mlp::Create({4}).status().message(), HasSubstr("at least 2 layer sizes"));
  EXPECT_THAT(Mlp::Create({4, 0, 2}).status().message(), HasSubstr("layer size 1 (0)"));
  EXPECT_THAT(Mlp::Create({4, -3, 2}).status().message(), HasSubstr("layer size 1 (-3)"));
  EXPECT_THAT(Mlp::Create({100000, 100000, 2}).status().message(),
              HasSubstr("more than 100000000 parameters"));
  EXPECT_THAT(Mlp::Create(std::vector<int64_t>(65, 2)).status().message(), HasSubstr("at most 64"));
}

TEST(MlpTest, CopyFromCopiesParametersAndRejectsAnotherArchitecture) {
  auto a = Mlp::Create({3, 8, 2}, {.seed = 1});
  auto b = Mlp::Create({3, 8, 2}, {.seed = 2});
  auto other = Mlp::Create({3, 9, 2}, {.seed = 2});
  auto elu = Mlp::Create({3, 8, 2}, {.activation = Activation::kElu});
  ASSERT_TRUE(a.ok() && b.ok() && other.ok() && elu.ok());
  ASSERT_TRUE(b->CopyFrom(*a).ok());
  EXPECT_EQ(b->Parameters(), a->Parameters());
  const std::vector<float> before = b->Parameters();
  absl::Status s = b->CopyFrom(*other);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("[3, 9, 2] relu differs from [3, 8, 2] relu"));
  EXPECT_FALSE(b->CopyFrom(*elu).ok());
  EXPECT_EQ(b->Parameters(), before);
}

TEST(MlpTest, SoftUpdateIsPolyakAveraging) {
  auto target = MlpT<double>::Create({3, 4, 2}, {.seed = 1});
  auto online = MlpT<double>::Create({3, 4, 2}, {.seed = 2});
  ASSERT_TRUE(target.ok() && online.ok());
  ASSERT_TRUE(online->SetParameters(std::vector<double>(online->num_parameters(), 1.0)).ok());
  const std::vector<double> before = target->Parameters();
  ASSERT_TRUE(target->SoftUpdate(*online, 0.25).ok());
  const std::vector<double> after = target->Parameters();
  for (size_t i = 0; i < before.size(); ++i) EXPECT_DOUBLE_EQ(after[i], 0.75 * before[i] + 0.25);
  ASSERT_TRUE(target->SoftUpdate(*online, 0.0).ok());
  EXPECT_EQ(target->Parameters(), after);
  ASSERT_TRUE(target->SoftUpdate(*online, 1.0).ok());
  EXPECT_EQ(target->Parameters(), online->Parameters());
}

TEST(MlpTest, SoftUpdateRejectsTauOutsideTheUnitIntervalAndAnotherArchitecture) {
  auto a = Mlp::Create({3, 4, 2});
  auto b = Mlp::Create({3, 4, 2});
  auto c = Mlp::Create({3, 4, 4, 2});
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_THAT(a->SoftUpdate(*b, 1.5).message(), HasSubstr("tau (1.5) must be in [0, 1]"));
  EXPECT_FALSE(a->SoftUpdate(*b, -0.1).ok());
  EXPECT_FALSE(a->SoftUpdate(*b, std::nan("")).ok());
  EXPECT_FALSE(a->SoftUpdate(*c, 0.5).ok());
}

TEST(MlpTest, ActivationNamesParseBack) {
  for (Activation a : {Activation::kRelu, Activation::kElu, Activation::kTanh}) {
    auto parsed = ParseActivation(ActivationName(a));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, a);
  }
  EXPECT_THAT(ParseActivation("sigmoid").status().message(), HasSubstr("unknown activation"));
}

TEST(MlpDeathTest, ForwardWithTheWrongInputSizeAborts) {
  auto net = Mlp::Create({3, 4, 2});
  ASSERT_TRUE(net.ok());
  EXPECT_DEATH(net->Forward(Mlp::Matrix::Zero(5, 2)), "input has 5 rows");
  EXPECT_DEATH(net->Predict(Mlp::Matrix::Zero(5, 2)), "expects 3");
}

}  // namespace
}  // namespace rpl::policy
