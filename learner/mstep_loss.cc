#include "learner/mstep_loss.h"

#include <cmath>

namespace rpl::learner {
namespace {

constexpr double kHalfLog2Pi = 0.91893853320467274178;  // log(sqrt(2 pi))

}  // namespace

MStepResult MStepLoss(const Eigen::Ref<const Eigen::MatrixXd>& raw, const MStepBatch& batch,
                      const MStepMultipliers& alpha, const policy::HybridPolicyOptions& options) {
  const int b = static_cast<int>(raw.cols());
  const int m = static_cast<int>(batch.torque.cols());
  const policy::HybridDistribution online = policy::MakeDistribution(raw, options);
  const policy::HybridDistribution& target = batch.target;
  const double span = options.max_std - options.min_std;
  const double inv_b = 1.0 / b;
  MStepResult r;
  r.grad_raw.setZero(policy::kHeadSize, b);
  for (int i = 0; i < b; ++i) {
    const double mu = online.mean[i], sd = online.std[i];
    const double mu_t = target.mean[i], sd_t = target.std[i];
    double nll = 0.0, d_mu = 0.0, d_sd = 0.0;
    double q_gear[policy::kNumGearActions] = {0.0, 0.0, 0.0};
    const bool exact_gear = batch.gear_weights.size() > 0;
    for (int j = 0; j < m; ++j) {
      const double w = batch.weights(i, j);
      const double t = batch.torque(i, j);
      // Mean part: N(t; mu, sd_t).  Std part: N(t; mu_t, sd).
      const double zm = (t - mu) / sd_t;
      const double zs = (t - mu_t) / sd;
      nll += w * (0.5 * zm * zm + std::log(sd_t) + kHalfLog2Pi);
      nll += w * (0.5 * zs * zs + std::log(sd) + kHalfLog2Pi);
      d_mu += -w * (t - mu) / (sd_t * sd_t);
      d_sd += w * (1.0 / sd - (t - mu_t) * (t - mu_t) / (sd * sd * sd));
      if (!exact_gear) {
        const int g = batch.gear(i, j);
        nll -= w * online.log_probs(g, i);
        q_gear[g] += w;
      }
    }
    if (exact_gear) {
      for (int k = 0; k < policy::kNumGearActions; ++k) {
        q_gear[k] = batch.gear_weights(k, i);
        nll -= q_gear[k] * online.log_probs(k, i);
      }
    }
    // Decoupled KL(target || online).
    const double kl_mu = (mu - mu_t) * (mu - mu_t) / (2.0 * sd_t * sd_t);
    const double kl_sd = std::log(sd / sd_t) + sd_t * sd_t / (2.0 * sd * sd) - 0.5;
    d_mu += alpha.mean * (mu - mu_t) / (sd_t * sd_t);
    d_sd += alpha.std * (1.0 / sd - sd_t * sd_t / (sd * sd * sd));
    double kl_g = 0.0;
    for (int k = 0; k < policy::kNumGearActions; ++k) {
      const double p_t = std::exp(target.log_probs(k, i));
      const double p = std::exp(online.log_probs(k, i));
      if (p_t > 0.0) kl_g += p_t * (target.log_probs(k, i) - online.log_probs(k, i));
      // d/dlogit_k of -sum_j w_j log p(g_j) (weights sum to 1) and of alpha * KL.
      double wsum = q_gear[0] + q_gear[1] + q_gear[2];
      r.grad_raw(2 + k, i) = inv_b * ((wsum * p - q_gear[k]) + alpha.gear * (p - p_t));
    }
    // Chain rule to the raw outputs.
    r.grad_raw(0, i) = inv_b * d_mu * (1.0 - mu * mu);
    const double s = (sd - options.min_std) / span;  // sigmoid(raw_std)
    r.grad_raw(1, i) = inv_b * d_sd * span * s * (1.0 - s);
    r.nll += inv_b * nll;
    r.kl_mean += inv_b * kl_mu;
    r.kl_std += inv_b * kl_sd;
    r.kl_gear += inv_b * kl_g;
  }
  r.loss = r.nll + alpha.mean * r.kl_mean + alpha.std * r.kl_std + alpha.gear * r.kl_gear;
  return r;
}

}  // namespace rpl::learner
