// MPO (Abdolmaleki et al. 2018) with a Retrace critic (Munos et al. 2016) for the hybrid
// torque x gear action, as in the paper (Section 3). One class serves both agents: the RL agent
// (observation s, its action applied as it is) and the RPL agent (s augmented with the source
// actions; the action is a residual, its output initialised to zero).
//
// An update, on a batch of replayed sequences of L = T + 1 steps:
//  1. Target actor at every state; M actions sampled per state; target critic on them.
//  2. Critic: Retrace targets on the T transitions (V from the sampled Q, truncated importance
//     weights c = lambda * min(1, pi/mu)), squared loss, Adam, global-norm clipping.
//  3. E-step on the first T states: weights softmax(Q/eta), temperature dual on eta.
//  4. M-step: weighted maximum likelihood with decoupled KL constraints on the mean, the std
//     and the categorical; Lagrange multipliers through softplus with their own Adam.
//  5. Every target_update_period updates the target networks copy the online ones.
//
// Not thread-safe: one thread calls Update(); Policy() may not run concurrently with it.
#ifndef RPL_LEARNER_MPO_LEARNER_H_
#define RPL_LEARNER_MPO_LEARNER_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "learner/adam.h"
#include "learner/mpo_math.h"
#include "policy/hybrid_policy.h"
#include "policy/mlp.h"
#include "replay/step_layout.h"

namespace rpl::learner {

// The widest hidden layer a config may ask for (a typo of 10^6 would allocate terabytes).
inline constexpr int64_t kMaxHiddenSize = 4096;

struct MpoConfig {
  std::vector<int64_t> hidden_sizes = {
      256, 256, 256};                  // actor and critic torsos (paper), each 1..kMaxHiddenSize
  double actor_learning_rate = 5e-5;   // Table 1
  double critic_learning_rate = 1e-4;  // Table 1
  double dual_learning_rate = 1e-2;    // temperature and KL multipliers
  double discount = 0.99;              // gamma, Table 1
  // Reward centering (Naik et al. 2024): a constant subtracted from every transition's reward
  // before the critic sees it, e.g. the source's mean reward per step. 0: off (the paper's).
  // A constant does not change which policy is best over a run, but the critic no longer has
  // to carry |r| / (1 - gamma) in every value (23 at gamma 0.99, 115 at 0.998), and a terminal
  // state (value 0) is no longer better than driving on. One transition is one plant step here:
  // with a decision interval of k steps the replayed reward is k steps' (rpl train refuses the
  // pair; the fleet's actors decide every step by default).
  double reward_center = 0.0;
  double retrace_lambda = 0.9;  // Table 1
  int num_samples = 40;         // M, Table 1
  double epsilon = 0.1;         // E-step KL bound
  double epsilon_mean = 0.1;    // Table 1
  double epsilon_std = 0.001;   // Table 1
  double epsilon_gear = 0.1;    // Table 1
  double initial_temperature = 1.0;
  double initial_alpha_mean = 1.0;
  double initial_alpha_std = 10.0;
  double initial_alpha_gear = 1.0;
  // The gear E-step of the bias-free head (policy.gear_head = prior): the gear target is
  // q(g) ~ p0(g) exp(Qbar_g / eta_g), p0 = softmax(source_gear_logit onehot(u_g,s)) the fixed
  // source prior, Qbar_g the critic's value of gear g averaged over the torque samples, and
  // eta_g = gear_temperature x the critic's RMS error (a moving average over updates, at least
  // min_gear_temperature_scale). The mode leaves the source's change only where an advantage
  // exceeds source_gear_logit x gear_temperature critic errors (the price of leaving the
  // source). With the summed head the gear E-step is MPO's: prior = the target policy, eta.
  double gear_temperature = 0.5;
  double min_gear_temperature_scale = 0.01;  // Q units
  // Floors of the temperature and of the three M-step multipliers (their raw values are
  // clamped so that a multiplier never sinks to where it takes thousands of updates to rise).
  double min_temperature = 1e-3;
  double min_alpha = 1e-3;
  int target_update_period = 100;  // updates between target-network copies
  // 1: one critic. 2: clipped double Q (Fujimoto et al. 2018): two critics learn the same
  // Retrace targets, and every value the learner acts on (the E-step's samples, the Retrace
  // bootstrap) is the smaller of the two target critics', so that the E-step does not pick the
  // samples one critic happens to overvalue.
  int num_critics = 1;
  double max_grad_norm = 40.0;  // global-norm clipping of each network's gradient
  // Initial std of the torque action (normalised units) and initial logit advantage of
  // "no gear change" over the others: where the policy starts exploring.
  double initial_std = 0.2;
  double initial_keep_gear_logit = 2.0;
  // Includes the gear head (YAML mpo.gear_residual: prior | summed; mpo.source_gear_logit).
  policy::HybridPolicyOptions policy;
  // Set by ReadMpoConfig for an unknown mpo.gear_residual; Validate() reports it.
  std::string gear_residual_error;
  // Columns per block when the target critic values many samples (N * M per update). Blocks
  // of about a thousand keep each layer's activations (256 x block floats) in the L2 cache and
  // their buffers off the page-fault path: 16384 took four times as long (docs/benchmarks.md).
  // Only speed depends on it: every column is valued on its own.
  int critic_block_columns = 1024;
  uint64_t seed = 1;
  absl::Status Validate() const;
};

// Replayed sequences, contiguous: data[(s * length + t) * width + k]. Each step holds the
// observation (obs_size floats), then torque, gear index, reward, discount, behaviour
// log-probability of the stored action (see StepLayout).
using StepLayout = replay::StepLayout;  // replay/step_layout.h

struct SequenceBatch {
  int num_sequences = 0;
  int length = 0;  // L = T + 1 steps
  std::vector<float> data;
};

struct UpdateStats {
  int64_t update = 0;
  double critic_loss = 0.0;
  // Variance of the Retrace targets over the batch: critic_loss / (0.5 target_variance) is the
  // share of the targets' variance the critic does not explain (the burn-in gate's test).
  double target_variance = 0.0;
  // Mean entropy (nats) of the online policy's gear distribution over the E-step states, and
  // the share of those states whose most probable gear index differs from the source's (RPL).
  double gear_entropy = 0.0;
  double gear_off_source = 0.0;
  double gear_temperature = 0.0;  // eta_g of this update (bias-free head)
  double q_mean = 0.0;
  double temperature = 0.0;
  double alpha_mean = 0.0, alpha_std = 0.0, alpha_gear = 0.0;
  double kl_mean = 0.0, kl_std = 0.0, kl_gear = 0.0;
  double critic_grad_norm = 0.0, actor_grad_norm = 0.0;
};

class MpoLearner {
 public:
  // `residual`: zero-initialise the actor's mean output (RPL). InvalidArgument for a bad config.
  static absl::StatusOr<std::unique_ptr<MpoLearner>> Create(int obs_size, const MpoConfig& config,
                                                            bool residual);

  // One gradient update. With `train_policy` false only the critic learns (the RPL agent before
  // its residual is applied: the replay holds no information about the residual's effect yet).
  // InvalidArgument if the batch's shape does not match.
  absl::StatusOr<UpdateStats> Update(const SequenceBatch& batch, bool train_policy = true);

  // The online policy at observations (obs_size x B).
  policy::HybridDistribution Policy(const Eigen::MatrixXf& obs) const;
  // The raw actor outputs, for shipping weights: the online actor.
  const policy::Mlp& actor() const { return actor_; }
  const policy::Mlp& critic() const { return critic_; }
  const StepLayout& layout() const { return layout_; }
  const MpoConfig& config() const { return config_; }
  int64_t num_updates() const { return updates_; }

  // Checkpoint: DIR/networks.rplw (online and target networks) and DIR/learner_state.bin
  // (optimiser moments, multipliers, counters), each written atomically.
  absl::Status Save(const std::string& dir) const;
  // Restores a checkpoint made by a learner of the same architecture; on error nothing changes.
  absl::Status Restore(const std::string& dir);

 private:
  MpoLearner() = default;
  // Critic input rows: observation, clipped torque. Its output: Q for each of the three gear
  // indices (one network pass values every gear: the gear expectations below are exact).
  int critic_input_size() const { return layout_.obs_size + 1; }
  // Q of `net` at (obs column, torque) for every column and gear index (kNumGearActions x n),
  // in blocks (critic_block_).
  Eigen::MatrixXf EvaluateCritic(const policy::Mlp& net, const Eigen::MatrixXf& obs,
                                 const std::vector<int>& obs_column, const Eigen::VectorXf& torque);
  // The target critics' value: target_critic_'s, or with two critics the smaller of the two.
  Eigen::MatrixXf EvaluateTargetCritics(const Eigen::MatrixXf& obs,
                                        const std::vector<int>& obs_column,
                                        const Eigen::VectorXf& torque);
  // One critic's regression step toward `g_target`; returns its loss (0.5 x MSE).
  absl::StatusOr<double> FitCritic(policy::Mlp* net, Adam* opt, const Eigen::MatrixXf& x,
                                   const std::vector<int>& gear_of_column,
                                   const Eigen::ArrayXXd& g_target, int t_len, double* q_mean,
                                   double* grad_norm);
  // The policy's raw outputs at `obs` turned into distributions, with the source gear prior of
  // the bias-free head (RPL).
  policy::HybridDistribution Distributions(const policy::Mlp& net,
                                           const Eigen::MatrixXf& obs) const;
  // Clamps the raw duals to their floors.
  void ClampDuals();
  // Copies the online critic(s) to their targets.
  absl::Status CopyTargetCritics();
  // The parts of Update, in order.
  struct UpdateState;
  absl::Status Unpack(const SequenceBatch& batch, UpdateState* u) const;
  void SampleTargetPolicy(UpdateState* u);
  absl::StatusOr<Eigen::ArrayXXd> CriticTargets(const UpdateState& u);
  absl::Status FitCritics(const UpdateState& u, const Eigen::ArrayXXd& g_target, UpdateStats* st);
  // E-step, M-step and the duals' step (fills the KL and the gear statistics of `st`).
  absl::Status ImprovePolicy(const UpdateState& u, UpdateStats* st);
  static Eigen::VectorXf ReplayedTorque(const UpdateState& u, const std::vector<int>& cols);

  MpoConfig config_;
  bool residual_ = false;  // RPL: the state carries the source's actions
  StepLayout layout_;
  policy::Mlp actor_, critic_, target_actor_, target_critic_;
  // The second critic of num_critics 2 (empty networks and no optimiser otherwise).
  policy::Mlp critic2_, target_critic2_;
  // Optional only because Adam has no empty state; always set after Create().
  std::optional<Adam> actor_opt_, critic_opt_, critic2_opt_;
  std::optional<AdamT<double>> dual_opt_;
  std::vector<double> dual_raw_;  // temperature, alpha_mean, alpha_std, alpha_gear (softplus)
  policy::PolicyRng rng_{1};
  int64_t updates_ = 0;
  double critic_mse_ema_ = -1.0;  // < 0: no update yet
  // EvaluateCritic's block buffers (input, output, hidden layers), kept between updates: fresh
  // memory for each block cost page faults.
  struct CriticBlock {
    Eigen::MatrixXf x, q, scratch;
  } critic_block_;
};

}  // namespace rpl::learner

#endif  // RPL_LEARNER_MPO_LEARNER_H_
