// The numerical pieces of MPO (Abdolmaleki et al. 2018) that do not involve networks: the
// non-parametric E-step with its temperature dual, the categorical E-step with a prior, the KL
// terms of the decoupled M-step constraints with their gradients, and Lagrange multipliers kept
// positive through a softplus. Batched over rows of Eigen arrays, in double precision.
//
// Preconditions (shapes, eta > 0) are programming errors, not data errors: a violated one ends
// the process with a message on stderr (Eigen's own checks are compiled out in Release).
// Values that come from configuration should be validated by the config's Validate() first.
// All functions are pure and thread-safe.
#ifndef RPL_LEARNER_MPO_MATH_H_
#define RPL_LEARNER_MPO_MATH_H_

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace rpl::learner {

// ---------------------------------------------------------------------------------------------
// E-step.

struct EStepResult {
  // B x M, row b = softmax_j(q(b, j) / eta); each row sums to 1.
  Eigen::ArrayXXd weights;
  // Temperature dual g(eta) = eta epsilon + eta mean_b(logsumexp_j(q(b, j) / eta) - log M).
  double loss = 0.0;
  // d loss / d eta = epsilon - kl_mean.
  double grad_eta = 0.0;
  // mean_b KL(weights_b || uniform over the M samples) >= 0.
  double kl_mean = 0.0;
};

// MPO's non-parametric E-step for B states with M >= 1 sampled actions each: q is B x M (Q of
// the samples), eta > 0 the temperature, epsilon the E-step KL bound. Stable for any finite q
// (logsumexp after subtracting the row maximum). Aborts if q is empty or eta is not > 0.
EStepResult TemperatureEStep(const Eigen::ArrayXXd& q, double eta, double epsilon);

// E-step over K categories with a prior: returns B x K rows q_k = prior_k exp(Q_k / eta) /
// sum_l prior_l exp(Q_l / eta). The prior need not be normalised; entries must be >= 0 with a
// positive sum per row (a zero prior gives a zero weight). Stable for any finite Q. Aborts if
// the shapes differ or eta is not > 0.
Eigen::ArrayXXd CategoricalEStep(const Eigen::ArrayXXd& prior, const Eigen::ArrayXXd& q,
                                 double eta);

// Row-wise logsumexp of an array (B x M -> B), stable; -inf for a row of -inf.
Eigen::ArrayXd RowLogSumExp(const Eigen::ArrayXXd& x);
// Row-wise softmax (B x M -> B x M), stable.
Eigen::ArrayXXd RowSoftmax(const Eigen::ArrayXXd& x);

// ---------------------------------------------------------------------------------------------
// KL terms of the M-step, KL(target || online), with gradients in the online parameters.

struct KlWithGradient {
  // The KL value: elementwise for the Gaussian terms; B x 1 (summed over categories) for the
  // categorical one.
  Eigen::ArrayXXd value;
  // Gradient of value with respect to the online parameter named by the function, same shape
  // as that parameter.
  Eigen::ArrayXXd grad;
};

// Mean part of the decoupled Gaussian KL, per element (e.g. B x action dimensions):
//   value = (mu - mu_target)^2 / (2 sigma_target^2),   grad = d/dmu = (mu - mu_target) /
//   sigma_target^2.
// The online standard deviation is replaced by the target's (decoupling). All three arrays
// the same shape, sigma_target > 0; aborts on a shape mismatch.
KlWithGradient DecoupledGaussianMeanKl(const Eigen::ArrayXXd& mu_target,
                                       const Eigen::ArrayXXd& sigma_target,
                                       const Eigen::ArrayXXd& mu);

// Standard-deviation part of the decoupled Gaussian KL, per element:
//   value = log(sigma / sigma_target) + sigma_target^2 / (2 sigma^2) - 1/2,
//   grad  = d/dsigma = 1 / sigma - sigma_target^2 / sigma^3.
// The online mean is replaced by the target's. Same shapes, sigmas > 0; aborts on a shape
// mismatch.
KlWithGradient DecoupledGaussianStdKl(const Eigen::ArrayXXd& sigma_target,
                                      const Eigen::ArrayXXd& sigma);

// KL(p_target || softmax(online_logits)) per row, summed over the K categories (0 log 0 = 0):
//   value(b) = sum_k p_k (log p_k - log_softmax(logits)_k)            (B x 1)
//   grad     = d value / d logits = softmax(logits) - p_target        (B x K)
// The gradient formula assumes each row of p_target sums to 1. Stable for any finite logits.
// Aborts on a shape mismatch.
KlWithGradient CategoricalKlFromLogits(const Eigen::ArrayXXd& p_target,
                                       const Eigen::ArrayXXd& online_logits);

// ---------------------------------------------------------------------------------------------
// Lagrange multipliers.

// softplus(x) = log(1 + exp(x)), stable for any x.
double Softplus(double x);
// Inverse of softplus for y > 0: log(exp(y) - 1), stable for large y.
double InverseSoftplus(double y);
// 1 / (1 + exp(-x)) = d softplus / dx, stable for any x.
double Sigmoid(double x);

// A positive Lagrange multiplier (MPO's temperature eta, or the M-step alphas) parameterised by
// an unconstrained raw value: value = softplus(raw) + min_value. An optimiser updates raw.
//
// With learner/adam.h: the caller keeps the raw values of all its multipliers in one
// std::vector<double> (AdamT<double> steps a flat span), and after each step writes them back
// with set_raw() (or keeps only the vector and uses Softplus / Sigmoid directly):
//   std::vector<double> raw = {eta.raw(), alpha.raw()};
//   std::vector<double> grad = {eta.RawGradient(e.grad_eta),
//                               alpha.RawGradient(MultiplierLossGradient(eps, kl))};
//   adam.Step(absl::MakeSpan(raw), grad);  eta.set_raw(raw[0]);  alpha.set_raw(raw[1]);
// Copyable; not thread-safe for writes.
class SoftplusDual {
 public:
  // A multiplier whose value() is initial_value. Aborts unless min_value >= 0 and
  // initial_value > min_value (both finite); use Create() for values from a config.
  explicit SoftplusDual(double initial_value, double min_value = 1e-8);
  // Same, but InvalidArgument naming the bad value instead of aborting.
  static absl::StatusOr<SoftplusDual> Create(double initial_value, double min_value = 1e-8);

  // softplus(raw) + min_value; always > min_value.
  double value() const { return Softplus(raw_) + min_value_; }
  double min_value() const { return min_value_; }
  double raw() const { return raw_; }
  void set_raw(double raw) { raw_ = raw; }
  // Chain rule for a loss L(value): dL/draw = dL/dvalue * sigmoid(raw).
  double RawGradient(double dloss_dvalue) const { return dloss_dvalue * Sigmoid(raw_); }

 private:
  double raw_ = 0.0;
  double min_value_ = 1e-8;
};

// MPO's dual loss for a multiplier alpha of a constraint KL <= epsilon, with the measured KL
// held constant: alpha (epsilon - kl). Minimising it raises alpha while KL > epsilon.
inline double MultiplierLoss(double alpha, double epsilon, double kl) {
  return alpha * (epsilon - kl);
}
// d MultiplierLoss / d alpha = epsilon - kl.
inline double MultiplierLossGradient(double epsilon, double kl) { return epsilon - kl; }

}  // namespace rpl::learner

#endif  // RPL_LEARNER_MPO_MATH_H_
