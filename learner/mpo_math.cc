#include "learner/mpo_math.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace rpl::learner {
namespace {

// Programming errors end the process with a message: continuing would read out of bounds in a
// Release build, where Eigen's own checks are compiled out.
[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "rpl::learner: %s\n", message.c_str());
  std::abort();
}

std::string ShapeString(const Eigen::ArrayXXd& a) { return absl::StrCat(a.rows(), "x", a.cols()); }

void CheckSameShape(const char* function, const char* name_a, const Eigen::ArrayXXd& a,
                    const char* name_b, const Eigen::ArrayXXd& b) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    Die(absl::StrCat(function, ": ", name_a, " is ", ShapeString(a), " but ", name_b, " is ",
                     ShapeString(b)));
  }
}

void CheckTemperature(const char* function, double eta) {
  if (!(eta > 0.0) || !std::isfinite(eta)) {
    Die(absl::StrCat(function, ": eta (", eta, ") has to be finite and > 0"));
  }
}

}  // namespace

Eigen::ArrayXd RowLogSumExp(const Eigen::ArrayXXd& x) {
  const Eigen::ArrayXd m = x.rowwise().maxCoeff();
  const Eigen::ArrayXd lse = m + (x.colwise() - m).exp().rowwise().sum().log();
  // A row of -inf has m = -inf and a NaN sum; its logsumexp is -inf.
  return (m == -std::numeric_limits<double>::infinity()).select(m, lse);
}

Eigen::ArrayXXd RowSoftmax(const Eigen::ArrayXXd& x) {
  const Eigen::ArrayXd m = x.rowwise().maxCoeff();
  Eigen::ArrayXXd e = (x.colwise() - m).exp();
  const Eigen::ArrayXd sum = e.rowwise().sum();
  e.colwise() /= sum;
  return e;
}

EStepResult TemperatureEStep(const Eigen::ArrayXXd& q, double eta, double epsilon) {
  CheckTemperature("TemperatureEStep", eta);
  if (q.size() == 0) Die(absl::StrCat("TemperatureEStep: q is ", ShapeString(q), ", empty"));
  const double log_m = std::log(static_cast<double>(q.cols()));

  // Shifted logits s = q / eta - max_j(q / eta) <= 0, so exp(s) cannot overflow.
  const Eigen::ArrayXXd z = q / eta;
  const Eigen::ArrayXd z_max = z.rowwise().maxCoeff();
  const Eigen::ArrayXXd s = z.colwise() - z_max;
  Eigen::ArrayXXd w = s.exp();
  const Eigen::ArrayXd sum = w.rowwise().sum();  // in [1, M]
  const Eigen::ArrayXd log_sum = sum.log();      // logsumexp(z) - z_max
  w.colwise() /= sum;

  // KL(w || uniform) = sum_j w_j log(w_j M) = sum_j w_j s_j - log_sum + log M, from the shifted
  // logits so that no large numbers cancel. Rounding can leave it a hair below zero.
  const Eigen::ArrayXd kl = ((w * s).rowwise().sum() - log_sum + log_m).max(0.0);

  EStepResult result;
  result.kl_mean = kl.mean();
  result.loss = eta * epsilon + eta * (z_max + log_sum - log_m).mean();
  result.grad_eta = epsilon - result.kl_mean;
  result.weights = std::move(w);
  return result;
}

Eigen::ArrayXXd CategoricalEStep(const Eigen::ArrayXXd& prior, const Eigen::ArrayXXd& q,
                                 double eta) {
  CheckTemperature("CategoricalEStep", eta);
  CheckSameShape("CategoricalEStep", "prior", prior, "q", q);
  // log(0) = -inf gives weight exactly 0.
  return RowSoftmax(prior.log() + q / eta);
}

KlWithGradient DecoupledGaussianMeanKl(const Eigen::ArrayXXd& mu_target,
                                       const Eigen::ArrayXXd& sigma_target,
                                       const Eigen::ArrayXXd& mu) {
  CheckSameShape("DecoupledGaussianMeanKl", "mu_target", mu_target, "sigma_target", sigma_target);
  CheckSameShape("DecoupledGaussianMeanKl", "mu_target", mu_target, "mu", mu);
  const Eigen::ArrayXXd inv_var = sigma_target.square().inverse();
  const Eigen::ArrayXXd diff = mu - mu_target;
  KlWithGradient result;
  result.value = 0.5 * diff.square() * inv_var;
  result.grad = diff * inv_var;
  return result;
}

KlWithGradient DecoupledGaussianStdKl(const Eigen::ArrayXXd& sigma_target,
                                      const Eigen::ArrayXXd& sigma) {
  CheckSameShape("DecoupledGaussianStdKl", "sigma_target", sigma_target, "sigma", sigma);
  const Eigen::ArrayXXd inv_sigma = sigma.inverse();
  const Eigen::ArrayXXd ratio_sq = (sigma_target * inv_sigma).square();  // sigma_t^2 / sigma^2
  KlWithGradient result;
  result.value = (sigma / sigma_target).log() + 0.5 * ratio_sq - 0.5;
  result.grad = inv_sigma * (1.0 - ratio_sq);
  return result;
}

KlWithGradient CategoricalKlFromLogits(const Eigen::ArrayXXd& p_target,
                                       const Eigen::ArrayXXd& online_logits) {
  CheckSameShape("CategoricalKlFromLogits", "p_target", p_target, "online_logits", online_logits);
  // log_softmax from logits shifted by their row maximum, so that large logits cancel exactly.
  const Eigen::ArrayXd max = online_logits.rowwise().maxCoeff();
  const Eigen::ArrayXXd shifted = online_logits.colwise() - max;
  const Eigen::ArrayXXd log_q = shifted.colwise() - shifted.exp().rowwise().sum().log();
  const Eigen::ArrayXXd terms =
      (p_target > 0.0).select(p_target * (p_target.log() - log_q), 0.0);  // 0 log 0 = 0
  KlWithGradient result;
  result.value = terms.rowwise().sum();
  result.grad = log_q.exp() - p_target;
  return result;
}

double Softplus(double x) {
  // log(1 + e^x) = max(x, 0) + log1p(e^-|x|).
  return std::max(x, 0.0) + std::log1p(std::exp(-std::abs(x)));
}

double InverseSoftplus(double y) {
  // log(e^y - 1) = y + log(1 - e^-y) = y + log(-expm1(-y)).
  return y + std::log(-std::expm1(-y));
}

double Sigmoid(double x) {
  if (x >= 0.0) return 1.0 / (1.0 + std::exp(-x));
  const double e = std::exp(x);
  return e / (1.0 + e);
}

namespace {

absl::Status ValidateDual(double initial_value, double min_value) {
  if (!std::isfinite(min_value) || min_value < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("SoftplusDual: min_value (", min_value, ") has to be finite and >= 0"));
  }
  if (!std::isfinite(initial_value) || !(initial_value > min_value)) {
    return absl::InvalidArgumentError(absl::StrCat("SoftplusDual: initial_value (", initial_value,
                                                   ") has to be finite and > min_value (",
                                                   min_value, ")"));
  }
  return absl::OkStatus();
}

}  // namespace

SoftplusDual::SoftplusDual(double initial_value, double min_value) : min_value_(min_value) {
  if (absl::Status s = ValidateDual(initial_value, min_value); !s.ok()) {
    Die(std::string(s.message()));
  }
  raw_ = InverseSoftplus(initial_value - min_value);
}

absl::StatusOr<SoftplusDual> SoftplusDual::Create(double initial_value, double min_value) {
  if (absl::Status s = ValidateDual(initial_value, min_value); !s.ok()) return s;
  return SoftplusDual(initial_value, min_value);
}

}  // namespace rpl::learner
