#include "policy/hybrid_policy.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"

namespace rpl::policy {
namespace {

constexpr double kHalfLog2Pi = 0.91893853320467274178;  // log(sqrt(2 pi))

}  // namespace

absl::Status HybridPolicyOptions::Validate() const {
  if (!(min_std > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("min_std (", min_std, ") must be > 0"));
  }
  if (!(max_std > min_std)) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_std (", max_std, ") must be > min_std (", min_std, ")"));
  }
  if (!(source_gear_logit >= 0.0 && source_gear_logit <= 20.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("source_gear_logit (", source_gear_logit, ") must be in [0, 20]"));
  }
  return absl::OkStatus();
}

const char* GearHeadName(GearHead head) { return head == GearHead::kSummed ? "summed" : "prior"; }

absl::StatusOr<GearHead> ParseGearHead(const std::string& name) {
  if (name == "summed") return GearHead::kSummed;
  if (name == "prior") return GearHead::kPrior;
  return absl::InvalidArgumentError(
      absl::StrCat("gear_residual '", name, "' must be 'summed' or 'prior'"));
}

void AddSourceGearPrior(const HybridPolicyOptions& options, const int* source_index,
                        Eigen::Ref<Eigen::MatrixXd> raw) {
  if (options.gear_head != GearHead::kPrior) return;
  for (Eigen::Index i = 0; i < raw.cols(); ++i) {
    raw(2 + std::clamp(source_index[i], 0, kNumGearActions - 1), i) += options.source_gear_logit;
  }
}

double HybridDistribution::LogProb(int i, double torque, int gear) const {
  double z = (torque - mean[i]) / std[i];
  return -0.5 * z * z - std::log(std[i]) - kHalfLog2Pi + log_probs(gear, i);
}

HybridDistribution MakeDistribution(const Eigen::Ref<const Eigen::MatrixXd>& raw,
                                    const HybridPolicyOptions& options) {
  const int b = static_cast<int>(raw.cols());
  HybridDistribution d;
  d.mean = raw.row(0).transpose().array().tanh();
  d.std = options.min_std + (options.max_std - options.min_std) *
                                (1.0 / (1.0 + (-raw.row(1).transpose().array()).exp()));
  d.log_probs.resize(kNumGearActions, b);
  for (int i = 0; i < b; ++i) {
    auto logits = raw.col(i).segment<kNumGearActions>(2).array();
    double m = logits.maxCoeff();
    double lse = m + std::log((logits - m).exp().sum());
    d.log_probs.col(i) = logits - lse;
  }
  return d;
}

uint64_t PolicyRng::Next() {
  uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

double PolicyRng::Uniform() { return (Next() >> 11) * 0x1.0p-53; }

double PolicyRng::Normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = Uniform(), u2 = Uniform();
  if (u1 < 1e-300) u1 = 1e-300;
  double r = std::sqrt(-2.0 * std::log(u1));
  spare_ = r * std::sin(2.0 * std::numbers::pi * u2);
  has_spare_ = true;
  return r * std::cos(2.0 * std::numbers::pi * u2);
}

HybridAction Sample(const HybridDistribution& d, int i, PolicyRng& rng) {
  HybridAction a;
  a.torque = d.mean[i] + d.std[i] * rng.Normal();
  double u = rng.Uniform(), c = 0.0;
  a.gear = kNumGearActions - 1;
  for (int k = 0; k < kNumGearActions; ++k) {
    c += std::exp(d.log_probs(k, i));
    if (u < c) {
      a.gear = k;
      break;
    }
  }
  return a;
}

HybridAction Mode(const HybridDistribution& d, int i) {
  HybridAction a;
  a.torque = d.mean[i];
  Eigen::Index k;
  d.log_probs.col(i).maxCoeff(&k);
  a.gear = static_cast<int>(k);
  return a;
}

}  // namespace rpl::policy
