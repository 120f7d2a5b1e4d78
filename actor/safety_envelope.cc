#include "actor/safety_envelope.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace rpl::actor {

absl::Status SafetyConfig::Validate() const {
  if (!(max_residual_torque_nm > 0) || !std::isfinite(max_residual_torque_nm)) {
    return absl::InvalidArgumentError(
        absl::StrCat("safety.max_residual_torque_nm (", max_residual_torque_nm, ") has to be > 0"));
  }
  if (!std::isfinite(min_torque_nm) || !std::isfinite(max_torque_nm) ||
      !(min_torque_nm < max_torque_nm)) {
    return absl::InvalidArgumentError(
        absl::StrCat("safety.max_torque_nm (", max_torque_nm,
                     ") has to be finite and > safety.min_torque_nm (", min_torque_nm, ")"));
  }
  if (!(max_policy_age_s >= 0) || !std::isfinite(max_policy_age_s)) {
    return absl::InvalidArgumentError(absl::StrCat("safety.max_policy_age_s (", max_policy_age_s,
                                                   ") has to be >= 0 (0: no limit)"));
  }
  return absl::OkStatus();
}

policy::TruckCommand ApplySafetyEnvelope(const SafetyConfig& s, policy::AgentKind kind,
                                         double source_torque_nm, int gear, int num_gears,
                                         policy::TruckCommand cmd, EnvelopeClamps* clamps) {
  *clamps = {};
  double t = cmd.torque_nm;
  if (!std::isfinite(t)) {
    t = kind == policy::AgentKind::kRpl && std::isfinite(source_torque_nm) ? source_torque_nm : 0.0;
    clamps->torque = true;
  }
  if (kind == policy::AgentKind::kRpl) {
    const double r = t - source_torque_nm;
    if (std::abs(r) > s.max_residual_torque_nm) {
      t = source_torque_nm + std::clamp(r, -s.max_residual_torque_nm, s.max_residual_torque_nm);
      clamps->residual = true;
    }
    clamps->residual_nm = t - source_torque_nm;
  }
  if (t < s.min_torque_nm || t > s.max_torque_nm) {
    t = std::clamp(t, s.min_torque_nm, s.max_torque_nm);
    clamps->torque = true;
  }
  int u = cmd.gear_change;
  if (u < -1 || u > 1) {
    u = std::clamp(u, -1, 1);
    clamps->gear = true;
  }
  if (gear + u < 1 || gear + u > num_gears) {
    u = 0;
    clamps->gear = true;
  }
  return {t, u};
}

}  // namespace rpl::actor
