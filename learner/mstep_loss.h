// The MPO M-step's loss for the hybrid policy head (policy/hybrid_policy.h): the weighted
// negative log-likelihood of the E-step's samples plus the decoupled KL terms, and its gradient
// at the network's raw output. Training code: the vehicles never link it.
#ifndef RPL_LEARNER_MSTEP_LOSS_H_
#define RPL_LEARNER_MSTEP_LOSS_H_

#include "Eigen/Core"
#include "policy/hybrid_policy.h"

namespace rpl::learner {

// The MPO M-step for B states with M actions each, sampled from the target (old) policy and
// weighted by the E-step. Decoupled (Abdolmaleki et al. 2018): the mean is fitted with the
// target's std and the std with the target's mean, each under its own KL constraint; the
// categorical under a third.
struct MStepBatch {
  Eigen::ArrayXXd torque;   // B x M sampled torques
  Eigen::ArrayXXi gear;     // B x M sampled gear indices
  Eigen::ArrayXXd weights;  // B x M, each row sums to 1
  // Optional, kNumGearActions x B, each column summing to 1: the E-step's gear distribution,
  // fitted instead of the sampled gears' weights (an exact categorical E-step). Empty: the
  // gears of the samples, weighted by `weights`.
  Eigen::ArrayXXd gear_weights;
  policy::HybridDistribution target;
};

struct MStepMultipliers {
  double mean = 1.0;  // alpha_mu
  double std = 1.0;   // alpha_sigma
  double gear = 1.0;  // alpha_d
};

struct MStepResult {
  double loss = 0.0;         // weighted NLL terms + alpha * KL terms, mean over states
  double nll = 0.0;          // the three weighted negative log-likelihoods, mean over states
  double kl_mean = 0.0;      // mean over states of KL(target || online) of the mean part
  double kl_std = 0.0;       // ... of the std part
  double kl_gear = 0.0;      // ... of the categorical
  Eigen::MatrixXd grad_raw;  // d loss / d raw online output, kHeadSize x B
};

// Loss and gradient at the online network's output `raw` (kHeadSize x B). The multipliers
// are constants here (their own loss is alpha * (epsilon - KL), see learner/).
MStepResult MStepLoss(const Eigen::Ref<const Eigen::MatrixXd>& raw, const MStepBatch& batch,
                      const MStepMultipliers& alpha, const policy::HybridPolicyOptions& options);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_MSTEP_LOSS_H_
