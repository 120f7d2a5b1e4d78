#include "learner/mpo_learner.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "learner/mstep_loss.h"
#include "learner/retrace.h"
#include "policy/agent_policy.h"
#include "policy/controller.h"

namespace rpl::learner {
namespace {

using policy::HybridDistribution;
using policy::kHeadSize;
using policy::kNumGearActions;

constexpr double kMinDual = 1e-8;

}  // namespace

absl::Status MpoConfig::Validate() const {
  auto fail = [](const std::string& field, double v, const char* what) {
    return absl::InvalidArgumentError(absl::StrCat(field, " (", v, ") ", what));
  };
  if (!gear_residual_error.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("mpo.", gear_residual_error));
  }
  if (hidden_sizes.empty()) return absl::InvalidArgumentError("mpo.hidden_sizes is empty");
  for (int64_t h : hidden_sizes) {
    if (h < 1 || h > kMaxHiddenSize) {
      return absl::InvalidArgumentError(
          absl::StrCat("mpo.hidden_sizes entry (", h, ") must be in [1, ", kMaxHiddenSize, "]"));
    }
  }
  if (!(actor_learning_rate > 0))
    return fail("mpo.actor_learning_rate", actor_learning_rate, "must be > 0");
  if (!(critic_learning_rate > 0))
    return fail("mpo.critic_learning_rate", critic_learning_rate, "must be > 0");
  if (!(dual_learning_rate > 0))
    return fail("mpo.dual_learning_rate", dual_learning_rate, "must be > 0");
  if (!(discount >= 0 && discount <= 1)) return fail("mpo.discount", discount, "must be in [0, 1]");
  if (!(retrace_lambda >= 0 && retrace_lambda <= 1))
    return fail("mpo.retrace_lambda", retrace_lambda, "must be in [0, 1]");
  if (num_samples < 1) return fail("mpo.num_samples", num_samples, "must be >= 1");
  for (auto [f, v] : {std::pair<const char*, double>{"mpo.epsilon", epsilon},
                      {"mpo.epsilon_mean", epsilon_mean},
                      {"mpo.epsilon_std", epsilon_std},
                      {"mpo.epsilon_gear", epsilon_gear},
                      {"mpo.initial_temperature", initial_temperature},
                      {"mpo.initial_alpha_mean", initial_alpha_mean},
                      {"mpo.initial_alpha_std", initial_alpha_std},
                      {"mpo.initial_alpha_gear", initial_alpha_gear}}) {
    if (!(v > 0)) return fail(f, v, "must be > 0");
  }
  if (!(gear_temperature > 0)) return fail("mpo.gear_temperature", gear_temperature, "must be > 0");
  if (!(min_gear_temperature_scale > 0)) {
    return fail("mpo.min_gear_temperature_scale", min_gear_temperature_scale, "must be > 0");
  }
  if (!(min_temperature > 0 && min_temperature < initial_temperature)) {
    return fail("mpo.min_temperature", min_temperature, "must be > 0 and < initial_temperature");
  }
  if (!(min_alpha > 0 &&
        min_alpha < std::min({initial_alpha_mean, initial_alpha_std, initial_alpha_gear}))) {
    return fail("mpo.min_alpha", min_alpha, "must be > 0 and below every initial_alpha");
  }
  if (target_update_period < 1)
    return fail("mpo.target_update_period", target_update_period, "must be >= 1");
  if (!std::isfinite(reward_center))
    return fail("mpo.reward_center", reward_center, "must be finite");
  if (num_critics != 1 && num_critics != 2)
    return fail("mpo.num_critics", num_critics, "must be 1 or 2");
  if (!(initial_std > policy.min_std && initial_std < policy.max_std)) {
    return fail("mpo.initial_std", initial_std, "must lie strictly between min_std and max_std");
  }
  if (critic_block_columns < 1)
    return fail("mpo.critic_block_columns", critic_block_columns, "must be >= 1");
  return policy.Validate();
}

absl::StatusOr<std::unique_ptr<MpoLearner>> MpoLearner::Create(int obs_size,
                                                               const MpoConfig& config,
                                                               bool residual) {
  RETURN_IF_ERROR(config.Validate());
  if (obs_size < 1) return absl::InvalidArgumentError("obs_size must be >= 1");
  std::unique_ptr<MpoLearner> l(new MpoLearner());
  l->config_ = config;
  l->residual_ = residual;
  if (residual && obs_size <= policy::kSourceGearChangeRow) {
    return absl::InvalidArgumentError(absl::StrCat("a residual learner's state (", obs_size,
                                                   " inputs) must hold the source's actions"));
  }
  l->layout_.obs_size = obs_size;
  std::vector<int64_t> actor_sizes = {obs_size};
  std::vector<int64_t> critic_sizes = {obs_size + 1};
  for (int64_t h : config.hidden_sizes) {
    actor_sizes.push_back(h);
    critic_sizes.push_back(h);
  }
  actor_sizes.push_back(kHeadSize);
  critic_sizes.push_back(kNumGearActions);
  policy::MlpOptions ao;
  ao.seed = config.seed;
  ao.zero_last_layer = residual;
  ASSIGN_OR_RETURN(l->actor_, policy::Mlp::Create(actor_sizes, ao));
  // Where exploration starts: std = initial_std, "keep gear" favoured.
  {
    auto& b = l->actor_.mutable_biases(l->actor_.num_layers() - 1);
    const auto& p = config.policy;
    double s = (config.initial_std - p.min_std) / (p.max_std - p.min_std);
    b(1) = static_cast<float>(std::log(s / (1 - s)));
    // The bias-free head starts from the source prior alone (policy/hybrid_policy.h).
    if (!(residual && p.gear_head == policy::GearHead::kPrior)) {
      b(3) = static_cast<float>(config.initial_keep_gear_logit);
    }
  }
  policy::MlpOptions co;
  co.seed = config.seed + 1;
  ASSIGN_OR_RETURN(l->critic_, policy::Mlp::Create(critic_sizes, co));
  if (config.num_critics == 2) {
    co.seed = config.seed + 2;
    ASSIGN_OR_RETURN(l->critic2_, policy::Mlp::Create(critic_sizes, co));
    l->target_critic2_ = l->critic2_;
  }
  l->target_actor_ = l->actor_;
  l->target_critic_ = l->critic_;
  AdamOptions a;
  a.learning_rate = config.actor_learning_rate;
  ASSIGN_OR_RETURN(l->actor_opt_, Adam::Create(l->actor_.num_parameters(), a));
  a.learning_rate = config.critic_learning_rate;
  ASSIGN_OR_RETURN(l->critic_opt_, Adam::Create(l->critic_.num_parameters(), a));
  if (config.num_critics == 2) {
    ASSIGN_OR_RETURN(l->critic2_opt_, Adam::Create(l->critic2_.num_parameters(), a));
  }
  a.learning_rate = config.dual_learning_rate;
  ASSIGN_OR_RETURN(l->dual_opt_, AdamT<double>::Create(4, a));
  l->dual_raw_ = {
      InverseSoftplus(config.initial_temperature), InverseSoftplus(config.initial_alpha_mean),
      InverseSoftplus(config.initial_alpha_std), InverseSoftplus(config.initial_alpha_gear)};
  l->rng_ = policy::PolicyRng(config.seed * 7919 + 17);
  return l;
}

HybridDistribution MpoLearner::Distributions(const policy::Mlp& net,
                                             const Eigen::MatrixXf& obs) const {
  Eigen::MatrixXd raw = net.Predict(obs).cast<double>();
  if (residual_) policy::AddSourceGearPriorFromObs(config_.policy, obs, raw);
  return policy::MakeDistribution(raw, config_.policy);
}

HybridDistribution MpoLearner::Policy(const Eigen::MatrixXf& obs) const {
  return Distributions(actor_, obs);
}

void MpoLearner::ClampDuals() {
  const double t_floor = InverseSoftplus(config_.min_temperature);
  const double a_floor = InverseSoftplus(config_.min_alpha);
  dual_raw_[0] = std::max(dual_raw_[0], t_floor);
  for (int k = 1; k < 4; ++k) dual_raw_[k] = std::max(dual_raw_[k], a_floor);
}

Eigen::MatrixXf MpoLearner::EvaluateCritic(const policy::Mlp& net, const Eigen::MatrixXf& obs,
                                           const std::vector<int>& obs_column,
                                           const Eigen::VectorXf& torque) {
  const int n = static_cast<int>(obs_column.size());
  const int rows = critic_input_size();
  const int os = layout_.obs_size;
  Eigen::MatrixXf q(kNumGearActions, n);
  Eigen::MatrixXf& x = critic_block_.x;
  for (int k0 = 0; k0 < n; k0 += config_.critic_block_columns) {
    const int k1 = std::min(n, k0 + config_.critic_block_columns);
    x.resize(rows, k1 - k0);
    for (int k = k0; k < k1; ++k) {
      auto col = x.col(k - k0);
      col.head(os) = obs.col(obs_column[k]);
      col(os) = std::clamp(torque[k], -1.0f, 1.0f);
    }
    net.PredictInto(x, &critic_block_.q, &critic_block_.scratch);
    q.middleCols(k0, k1 - k0) = critic_block_.q;
  }
  return q;
}

absl::Status MpoLearner::CopyTargetCritics() {
  RETURN_IF_ERROR(target_critic_.CopyFrom(critic_));
  if (config_.num_critics == 2) RETURN_IF_ERROR(target_critic2_.CopyFrom(critic2_));
  return absl::OkStatus();
}

Eigen::MatrixXf MpoLearner::EvaluateTargetCritics(const Eigen::MatrixXf& obs,
                                                  const std::vector<int>& obs_column,
                                                  const Eigen::VectorXf& torque) {
  Eigen::MatrixXf q = EvaluateCritic(target_critic_, obs, obs_column, torque);
  if (config_.num_critics == 2) {
    q = q.cwiseMin(EvaluateCritic(target_critic2_, obs, obs_column, torque));
  }
  return q;
}

absl::StatusOr<double> MpoLearner::FitCritic(policy::Mlp* net, Adam* opt, const Eigen::MatrixXf& x,
                                             const std::vector<int>& gear_of_column,
                                             const Eigen::ArrayXXd& g_target, int t_len,
                                             double* q_mean, double* grad_norm) {
  const int bt = static_cast<int>(x.cols());
  net->ZeroGradients();
  const Eigen::MatrixXf& q_online = net->Forward(x);
  Eigen::MatrixXf dq = Eigen::MatrixXf::Zero(kNumGearActions, bt);
  double loss = 0.0;
  *q_mean = 0.0;
  for (int k = 0; k < bt; ++k) {
    const int g = gear_of_column[k];
    const double err = q_online(g, k) - g_target(k / t_len, k % t_len);
    loss += 0.5 * err * err / bt;
    *q_mean += q_online(g, k) / bt;
    dq(g, k) = static_cast<float>(err / bt);
  }
  net->Backward(dq);
  std::vector<float> grads = net->Gradients();
  *grad_norm = ClipByGlobalNorm(grads, config_.max_grad_norm);
  RETURN_IF_ERROR(opt->Step(net, grads));
  return loss;
}

// One update's batch, laid out by column c = s * length + t, its target-policy samples and
// their values.
struct MpoLearner::UpdateState {
  int b = 0, len = 0, t_len = 0, n = 0, m = 0;
  Eigen::MatrixXf obs;
  Eigen::VectorXf rep_torque;
  Eigen::VectorXi rep_gear;
  Eigen::VectorXd mu_logp;
  Eigen::ArrayXXd reward, disc;
  // The first T states of each sequence (learned from), and states 1..T-1 (bootstrapped).
  std::vector<int> rep_col, next_col;
  HybridDistribution target;
  Eigen::ArrayXXd s_torque;   // n x m torque samples of the target policy
  Eigen::MatrixXf q_samples;  // kNumGearActions x (n * m): the target critic(s) on them
  Eigen::ArrayXXd target_p;   // kNumGearActions x n: the target's gear probabilities
  // Q of sample j at state c under the target's gear distribution (the exact expectation over
  // the three gears).
  double QMarginal(int c, int j) const {
    const auto col = q_samples.col(size_t(c) * m + j);
    double v = 0.0;
    for (int g = 0; g < kNumGearActions; ++g) v += target_p(g, c) * col(g);
    return v;
  }
};

absl::Status MpoLearner::Unpack(const SequenceBatch& batch, UpdateState* u) const {
  const int b = batch.num_sequences, len = batch.length, t_len = len - 1;
  const int w = layout_.width(), os = layout_.obs_size;
  if (b < 1 || len < 2 || batch.data.size() != size_t(b) * len * w) {
    return absl::InvalidArgumentError(
        absl::StrCat("batch of ", b, " sequences x ", len, " steps holds ", batch.data.size(),
                     " floats, expected ", size_t(b) * len * w, " (", w, " per step)"));
  }
  const int n = b * len;
  u->b = b;
  u->len = len;
  u->t_len = t_len;
  u->n = n;
  u->m = config_.num_samples;
  auto at = [&](int s, int t, int k) { return batch.data[(size_t(s) * len + t) * w + k]; };
  u->obs.resize(os, n);
  u->rep_torque.resize(n);
  u->rep_gear.resize(n);
  u->mu_logp.resize(n);
  u->reward.resize(b, t_len);
  u->disc.resize(b, t_len);
  for (int s = 0; s < b; ++s) {
    for (int t = 0; t < len; ++t) {
      const int c = s * len + t;
      for (int k = 0; k < os; ++k) u->obs(k, c) = at(s, t, k);
      u->rep_torque[c] = at(s, t, layout_.torque());
      u->rep_gear[c] =
          std::clamp(static_cast<int>(at(s, t, layout_.gear())), 0, kNumGearActions - 1);
      u->mu_logp[c] = at(s, t, layout_.log_prob());
      if (t < t_len) {
        u->reward(s, t) = at(s, t, layout_.reward()) - config_.reward_center;
        u->disc(s, t) = at(s, t, layout_.discount());
      }
    }
  }
  for (int s = 0; s < b; ++s) {
    for (int t = 0; t < t_len; ++t) u->rep_col.push_back(s * len + t);
    for (int t = 1; t < t_len; ++t) u->next_col.push_back(s * len + t);
  }
  return absl::OkStatus();
}

void MpoLearner::SampleTargetPolicy(UpdateState* u) {
  // Target policy and M torque samples per state, valued by the target critic for every gear
  // index at once.
  const int n = u->n, m = u->m;
  u->target = Distributions(target_actor_, u->obs);
  u->s_torque.resize(n, m);
  std::vector<int> sample_col(size_t(n) * m);
  Eigen::VectorXf sample_torque(size_t(n) * m);
  for (int c = 0; c < n; ++c) {
    for (int j = 0; j < m; ++j) {
      const double a = u->target.mean[c] + u->target.std[c] * rng_.Normal();
      u->s_torque(c, j) = a;
      size_t k = size_t(c) * m + j;
      sample_col[k] = c;
      sample_torque[k] = static_cast<float>(a);
    }
  }
  u->q_samples = EvaluateTargetCritics(u->obs, sample_col, sample_torque);
  u->target_p = u->target.log_probs.exp();
}

Eigen::VectorXf MpoLearner::ReplayedTorque(const UpdateState& u, const std::vector<int>& cols) {
  Eigen::VectorXf tq(cols.size());
  for (size_t k = 0; k < cols.size(); ++k) tq[k] = u.rep_torque[cols[k]];
  return tq;
}

absl::StatusOr<Eigen::ArrayXXd> MpoLearner::CriticTargets(const UpdateState& u) {
  const int b = u.b, len = u.len, t_len = u.t_len, m = u.m;
  Eigen::ArrayXXd v_t(b, t_len), q_t(b, std::max(0, t_len - 1)), log_rho(b, std::max(0, t_len - 1));
  for (int s = 0; s < b; ++s) {
    for (int t = 1; t <= t_len; ++t) {
      const int c = s * len + t;
      double v = 0.0;
      for (int j = 0; j < m; ++j) v += u.QMarginal(c, j);
      v_t(s, t - 1) = v / m;
      if (t < t_len) {
        // A deterministic step (policy/acting.h) stores kDeterministicLogProb: rho = 0.
        log_rho(s, t - 1) = u.target.LogProb(c, u.rep_torque[c], u.rep_gear[c]) - u.mu_logp[c];
      }
    }
  }
  if (t_len > 1) {
    Eigen::MatrixXf qn = EvaluateTargetCritics(u.obs, u.next_col, ReplayedTorque(u, u.next_col));
    for (int s = 0; s < b; ++s) {
      for (int t = 0; t < t_len - 1; ++t) {
        const int k = s * (t_len - 1) + t;
        q_t(s, t) = qn(u.rep_gear[u.next_col[k]], k);
      }
    }
  }
  return RetraceTargets(q_t, v_t, u.reward, u.disc, log_rho, config_.retrace_lambda);
}

absl::Status MpoLearner::FitCritics(const UpdateState& u, const Eigen::ArrayXXd& g_target,
                                    UpdateStats* st) {
  const int os = layout_.obs_size;
  const Eigen::VectorXf tq = ReplayedTorque(u, u.rep_col);
  Eigen::MatrixXf x(critic_input_size(), u.rep_col.size());
  for (size_t k = 0; k < u.rep_col.size(); ++k) {
    x.col(k).head(os) = u.obs.col(u.rep_col[k]);
    x(os, k) = std::clamp(tq[k], -1.0f, 1.0f);
  }
  const int bt = static_cast<int>(u.rep_col.size());
  std::vector<int> gear_of_column(bt);
  for (int k = 0; k < bt; ++k) gear_of_column[k] = u.rep_gear[u.rep_col[k]];
  const double g_mean = g_target.mean();
  st->target_variance = (g_target - g_mean).square().mean();
  ASSIGN_OR_RETURN(st->critic_loss, FitCritic(&critic_, &*critic_opt_, x, gear_of_column, g_target,
                                              u.t_len, &st->q_mean, &st->critic_grad_norm));
  if (config_.num_critics == 2) {
    // The loss and values reported are the two critics' means.
    double q2 = 0.0, norm2 = 0.0;
    ASSIGN_OR_RETURN(double loss2, FitCritic(&critic2_, &*critic2_opt_, x, gear_of_column, g_target,
                                             u.t_len, &q2, &norm2));
    st->critic_loss = 0.5 * (st->critic_loss + loss2);
    st->q_mean = 0.5 * (st->q_mean + q2);
    st->critic_grad_norm = 0.5 * (st->critic_grad_norm + norm2);
  }
  // The critic's mean squared error, averaged over updates: the unit of the gear price.
  const double mse = 2.0 * st->critic_loss;
  critic_mse_ema_ = critic_mse_ema_ < 0 ? mse : 0.99 * critic_mse_ema_ + 0.01 * mse;
  return absl::OkStatus();
}

absl::Status MpoLearner::ImprovePolicy(const UpdateState& u, UpdateStats* st_out) {
  UpdateStats& st = *st_out;
  const int bt = static_cast<int>(u.rep_col.size()), m = u.m, os = layout_.obs_size;
  const Eigen::MatrixXf& obs = u.obs;
  const std::vector<int>& rep_col = u.rep_col;
  const HybridDistribution& target = u.target;
  const Eigen::ArrayXXd& target_p = u.target_p;
  const Eigen::MatrixXf& q_samples = u.q_samples;
  const Eigen::ArrayXXd& s_torque = u.s_torque;
  auto q_marginal = [&](int c, int j) { return u.QMarginal(c, j); };
  // 3. E-step on the first T states of each sequence: torque weights from the gear-marginal
  //    Q of each sample; the gear distribution from the exact categorical E-step.
  Eigen::ArrayXXd q_e(bt, m);
  Eigen::ArrayXXd q_bar(bt, kNumGearActions), gear_prior(bt, kNumGearActions);
  std::vector<int> source_index(bt, 1);  // the source's gear index (RPL), else "no change"
  const bool prior_head = residual_ && config_.policy.gear_head == policy::GearHead::kPrior;
  for (int k = 0; k < bt; ++k) {
    const int c = rep_col[k];
    q_bar.row(k).setZero();
    for (int j = 0; j < m; ++j) {
      q_e(k, j) = q_marginal(c, j);
      for (int g = 0; g < kNumGearActions; ++g) q_bar(k, g) += q_samples(g, size_t(c) * m + j);
    }
    q_bar.row(k) /= m;
    if (prior_head) {
      source_index[k] = policy::SourceGearIndex(obs(policy::kSourceGearChangeRow, c));
      for (int g = 0; g < kNumGearActions; ++g) {
        gear_prior(k, g) = g == source_index[k] ? std::exp(config_.policy.source_gear_logit) : 1.0;
      }
    } else {
      gear_prior.row(k) = target_p.col(c).transpose();
    }
  }
  const double eta = Softplus(dual_raw_[0]) + kMinDual;
  EStepResult e = TemperatureEStep(q_e, eta, config_.epsilon);
  // The bias-free head's temperature, in units of the critic's RMS error: the price of leaving
  // the source (kappa times it) grows with what the critic does not know.
  const double gear_eta =
      config_.gear_temperature *
      std::max(std::sqrt(std::max(critic_mse_ema_, 0.0)), config_.min_gear_temperature_scale);
  st.gear_temperature = gear_eta;
  const Eigen::ArrayXXd gear_q = CategoricalEStep(gear_prior, q_bar, prior_head ? gear_eta : eta);

  // 4. M-step.
  MStepBatch mb;
  mb.torque.resize(bt, m);  // mb.gear stays empty: the gear part is fitted to gear_weights
  mb.weights = e.weights;
  mb.gear_weights = gear_q.transpose();
  mb.target.mean.resize(bt);
  mb.target.std.resize(bt);
  mb.target.log_probs.resize(kNumGearActions, bt);
  Eigen::MatrixXf obs_e(os, bt);
  for (int k = 0; k < bt; ++k) {
    const int c = rep_col[k];
    mb.torque.row(k) = s_torque.row(c);
    mb.target.mean[k] = target.mean[c];
    mb.target.std[k] = target.std[c];
    mb.target.log_probs.col(k) = target.log_probs.col(c);
    obs_e.col(k) = obs.col(c);
  }
  MStepMultipliers alpha{Softplus(dual_raw_[1]) + kMinDual, Softplus(dual_raw_[2]) + kMinDual,
                         Softplus(dual_raw_[3]) + kMinDual};
  actor_.ZeroGradients();
  Eigen::MatrixXd raw_online = actor_.Forward(obs_e).cast<double>();
  if (residual_) policy::AddSourceGearPriorFromObs(config_.policy, obs_e, raw_online);
  MStepResult mr = MStepLoss(raw_online, mb, alpha, config_.policy);
  // The prior is a constant shift of the logits: the gradient passes through unchanged.
  actor_.Backward(mr.grad_raw.cast<float>());
  std::vector<float> grads = actor_.Gradients();
  st.actor_grad_norm = ClipByGlobalNorm(grads, config_.max_grad_norm);
  RETURN_IF_ERROR(actor_opt_->Step(&actor_, grads));
  {
    const HybridDistribution online = policy::MakeDistribution(raw_online, config_.policy);
    for (int k = 0; k < bt; ++k) {
      const auto lp = online.log_probs.col(k);
      st.gear_entropy -= (lp.exp() * lp).sum() / bt;
      if (residual_) {
        Eigen::Index mode;
        lp.maxCoeff(&mode);
        if (mode != source_index[k]) st.gear_off_source += 1.0 / bt;
      }
    }
  }

  // 5. Duals: d/d raw of eta * (eps + ...) and of alpha * (eps_x - KL_x), then their floors.
  std::vector<double> dual_grad = {e.grad_eta * Sigmoid(dual_raw_[0]),
                                   (config_.epsilon_mean - mr.kl_mean) * Sigmoid(dual_raw_[1]),
                                   (config_.epsilon_std - mr.kl_std) * Sigmoid(dual_raw_[2]),
                                   (config_.epsilon_gear - mr.kl_gear) * Sigmoid(dual_raw_[3])};
  RETURN_IF_ERROR(dual_opt_->Step(absl::MakeSpan(dual_raw_), dual_grad));
  ClampDuals();

  st.kl_mean = mr.kl_mean;
  st.kl_std = mr.kl_std;
  st.kl_gear = mr.kl_gear;
  return absl::OkStatus();
}

absl::StatusOr<UpdateStats> MpoLearner::Update(const SequenceBatch& batch, bool train_policy) {
  UpdateState u;
  RETURN_IF_ERROR(Unpack(batch, &u));
  // 1. Target policy samples; 2. the critic(s) toward Retrace targets.
  SampleTargetPolicy(&u);
  ASSIGN_OR_RETURN(const Eigen::ArrayXXd g_target, CriticTargets(u));
  UpdateStats st;
  RETURN_IF_ERROR(FitCritics(u, g_target, &st));
  // 3.-5. E-step, M-step, duals (not before the residual gate opens: only the critic learns).
  if (train_policy) RETURN_IF_ERROR(ImprovePolicy(u, &st));
  ++updates_;
  if (updates_ % config_.target_update_period == 0) {
    if (train_policy) RETURN_IF_ERROR(target_actor_.CopyFrom(actor_));
    RETURN_IF_ERROR(CopyTargetCritics());
  }
  st.update = updates_;
  st.temperature = Softplus(dual_raw_[0]) + kMinDual;
  st.alpha_mean = Softplus(dual_raw_[1]) + kMinDual;
  st.alpha_std = Softplus(dual_raw_[2]) + kMinDual;
  st.alpha_gear = Softplus(dual_raw_[3]) + kMinDual;
  return st;
}

}  // namespace rpl::learner
