// Retrace (Munos et al. 2016) critic targets in the continuous-action form used by MPO, and the
// squared critic loss on them. Pure, batched numerics on Eigen arrays; no networks here.
#ifndef RPL_LEARNER_RETRACE_H_
#define RPL_LEARNER_RETRACE_H_

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rpl::learner {

// Retrace targets G for B sequences of T >= 1 replayed steps (rows = sequences, columns =
// time). With Q_j, V_j, c_j the values at step j and c_j = lambda_j * min(1, exp(log_rho_j)):
//   G_{T-1} = r_{T-1} + d_{T-1} V_T
//   G_i     = r_i + d_i (V_{i+1} - c_{i+1} Q_{i+1} + c_{i+1} G_{i+1}),   i = T-2 .. 0
// The critic then regresses its online Q at the replayed actions of steps 0..T-1 on G.
//
// Arguments (column k of each is the step named after it, k = 0, 1, ...):
//   q_t      B x (T-1)  target Q at the replayed actions of steps 1..T-1
//   v_t      B x T      target V (mean target Q over policy samples) at steps 1..T
//   r        B x T      rewards of steps 0..T-1
//   d        B x T      discount x continuation of steps 0..T-1 (0 after a terminal)
//   log_rho  B x (T-1)  log pi(a|s) / mu(a|s) at steps 1..T-1 (may be +-inf)
//   lambda   B x (T-1), or 1 x 1 broadcast to every step; each in [0, 1]
// Returns G, B x T. T is r.cols(). InvalidArgument naming the first argument whose shape does
// not match r's (or a lambda outside [0, 1], or T == 0). No check for finiteness: a NaN input
// gives NaN targets in its row only. Cost O(B T), vectorised over the batch.
absl::StatusOr<Eigen::ArrayXXd> RetraceTargets(const Eigen::ArrayXXd& q_t,
                                               const Eigen::ArrayXXd& v_t, const Eigen::ArrayXXd& r,
                                               const Eigen::ArrayXXd& d,
                                               const Eigen::ArrayXXd& log_rho,
                                               const Eigen::ArrayXXd& lambda);
// Same with one lambda for every sequence and step.
absl::StatusOr<Eigen::ArrayXXd> RetraceTargets(const Eigen::ArrayXXd& q_t,
                                               const Eigen::ArrayXXd& v_t, const Eigen::ArrayXXd& r,
                                               const Eigen::ArrayXXd& d,
                                               const Eigen::ArrayXXd& log_rho, double lambda);

// The truncated importance weights c_j = lambda_j * min(1, exp(log_rho_j)) that RetraceTargets
// uses; lambda is log_rho's shape or 1 x 1. No validation beyond Eigen's debug asserts.
Eigen::ArrayXXd RetraceTraceCoefficients(const Eigen::ArrayXXd& log_rho,
                                         const Eigen::ArrayXXd& lambda);

struct RetraceLossResult {
  // 0.5 (G - q_tm1)^2 elementwise, B x T.
  Eigen::ArrayXXd loss;
  // d loss / d q_tm1 = q_tm1 - G elementwise (G held constant), B x T.
  Eigen::ArrayXXd grad_q_tm1;
};

// Critic loss on Retrace targets: q_tm1 is the online Q at the replayed actions of steps
// 0..T-1 (B x T), targets the G of RetraceTargets (B x T). InvalidArgument if the shapes
// differ. The caller averages (e.g. loss.mean(), and grad_q_tm1 / (B T)) as it sees fit.
absl::StatusOr<RetraceLossResult> RetraceLoss(const Eigen::ArrayXXd& q_tm1,
                                              const Eigen::ArrayXXd& targets);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_RETRACE_H_
