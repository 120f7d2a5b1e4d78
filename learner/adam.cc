#include "learner/adam.h"

#include <cmath>

#include "Eigen/Core"
#include "absl/strings/str_cat.h"

namespace rpl::learner {
namespace {

template <typename Scalar>
using ArrayMap = Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>>;
template <typename Scalar>
using ConstArrayMap = Eigen::Map<const Eigen::Array<Scalar, Eigen::Dynamic, 1>>;

}  // namespace

absl::Status AdamOptions::Validate() const {
  if (!(learning_rate > 0.0) || !std::isfinite(learning_rate)) {
    return absl::InvalidArgumentError(
        absl::StrCat("learning_rate (", learning_rate, ") has to be finite and > 0"));
  }
  if (!(beta1 >= 0.0 && beta1 < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("beta1 (", beta1, ") has to be in [0, 1)"));
  }
  if (!(beta2 >= 0.0 && beta2 < 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat("beta2 (", beta2, ") has to be in [0, 1)"));
  }
  if (!(epsilon > 0.0) || !std::isfinite(epsilon)) {
    return absl::InvalidArgumentError(
        absl::StrCat("epsilon (", epsilon, ") has to be finite and > 0"));
  }
  return absl::OkStatus();
}

template <typename Scalar>
absl::StatusOr<AdamT<Scalar>> AdamT<Scalar>::Create(int64_t num_parameters,
                                                    const AdamOptions& options) {
  absl::Status s = options.Validate();
  if (!s.ok()) return s;
  if (num_parameters < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_parameters (", num_parameters, ") has to be >= 0"));
  }
  return AdamT(num_parameters, options);
}

template <typename Scalar>
absl::Status AdamT<Scalar>::Step(absl::Span<Scalar> params, absl::Span<const Scalar> grads) {
  const auto n = static_cast<Eigen::Index>(m_.size());
  if (static_cast<Eigen::Index>(params.size()) != n ||
      static_cast<Eigen::Index>(grads.size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat("Adam::Step: optimiser has ", n,
                                                   " parameters, got ", params.size(),
                                                   " parameters and ", grads.size(), " gradients"));
  }
  ConstArrayMap<Scalar> g(grads.data(), n);
  if (!g.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrCat("Adam::Step: non-finite gradient at step ", step_ + 1));
  }
  ++step_;
  const double t = static_cast<double>(step_);
  const double bias1 = 1.0 - std::pow(options_.beta1, t);
  const double bias2 = 1.0 - std::pow(options_.beta2, t);
  const auto b1 = static_cast<Scalar>(options_.beta1);
  const auto b2 = static_cast<Scalar>(options_.beta2);
  const auto step_size = static_cast<Scalar>(options_.learning_rate / bias1);
  const auto inv_bias2 = static_cast<Scalar>(1.0 / bias2);
  const auto eps = static_cast<Scalar>(options_.epsilon);
  // One plain loop, not an Eigen expression over these buffers: Eigen vectorises a Map of
  // memory it did not allocate after a scalar head up to the first aligned address, and its
  // packet sqrt (EIGEN_FAST_MATH) and the compiler's scalar code (fused multiply-adds) round
  // differently, so the update depended on where the heap put the vectors, and rpl train's
  // curves on its --out path. The compiler vectorises this loop the same way for every element.
  const Scalar one_b1 = Scalar(1) - b1, one_b2 = Scalar(1) - b2;
  Scalar* const p = params.data();
  Scalar* const m = m_.data();
  Scalar* const v = v_.data();
  const Scalar* const gr = grads.data();
  for (Eigen::Index i = 0; i < n; ++i) {
    m[i] = b1 * m[i] + one_b1 * gr[i];
    v[i] = b2 * v[i] + one_b2 * (gr[i] * gr[i]);
    p[i] -= step_size * m[i] / (std::sqrt(v[i] * inv_bias2) + eps);
  }
  return absl::OkStatus();
}

template <typename Scalar>
absl::Status AdamT<Scalar>::Step(policy::MlpT<Scalar>* net) {
  net->GetGradients(&scratch_grads_);
  return Step(net, scratch_grads_);
}

template <typename Scalar>
absl::Status AdamT<Scalar>::Step(policy::MlpT<Scalar>* net, absl::Span<const Scalar> grads) {
  net->GetParameters(&scratch_params_);
  absl::Status s = Step(absl::MakeSpan(scratch_params_), grads);
  if (!s.ok()) return s;
  return net->SetParameters(scratch_params_);
}

template <typename Scalar>
absl::Status AdamT<Scalar>::ImportState(AdamStateT<Scalar> state) {
  const auto n = static_cast<Eigen::Index>(m_.size());
  if (static_cast<Eigen::Index>(state.m.size()) != n ||
      static_cast<Eigen::Index>(state.v.size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat("Adam::ImportState: optimiser has ", n,
                                                   " parameters, state has m of ", state.m.size(),
                                                   " and v of ", state.v.size()));
  }
  if (state.step < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("Adam::ImportState: step (", state.step, ") has to be >= 0"));
  }
  ConstArrayMap<Scalar> m(state.m.data(), n);
  ConstArrayMap<Scalar> v(state.v.data(), n);
  if (!m.allFinite() || !v.allFinite() || (n > 0 && v.minCoeff() < Scalar(0))) {
    return absl::InvalidArgumentError(
        "Adam::ImportState: m and v have to be finite and v non-negative");
  }
  step_ = state.step;
  m_ = std::move(state.m);
  v_ = std::move(state.v);
  return absl::OkStatus();
}

template <typename Scalar>
double ClipByGlobalNorm(absl::Span<Scalar> grads, double max_norm) {
  // One sum in index order: a vectorised reduction over memory Eigen did not allocate peels
  // at the first aligned address, so its rounding could depend on where the heap put the
  // gradients. (rpl train's curves do depend on its --out path; this sum was not the cause.)
  double sq = 0.0;
  for (const Scalar x : grads) sq += static_cast<double>(x) * static_cast<double>(x);
  const double norm = std::sqrt(sq);
  if (max_norm > 0.0 && std::isfinite(norm) && norm > max_norm) {
    ArrayMap<Scalar>(grads.data(), static_cast<Eigen::Index>(grads.size())) *=
        static_cast<Scalar>(max_norm / norm);
  }
  return norm;
}

double ClipByGlobalNorm(std::vector<float>& grads, double max_norm) {
  return ClipByGlobalNorm(absl::MakeSpan(grads), max_norm);
}

double ClipByGlobalNorm(std::vector<double>& grads, double max_norm) {
  return ClipByGlobalNorm(absl::MakeSpan(grads), max_norm);
}

template class AdamT<float>;
template class AdamT<double>;
template double ClipByGlobalNorm<float>(absl::Span<float>, double);
template double ClipByGlobalNorm<double>(absl::Span<double>, double);

}  // namespace rpl::learner
