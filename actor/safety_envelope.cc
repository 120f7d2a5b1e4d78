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
  if (!(driver_brake_threshold_mps2 < 0) || !std::isfinite(driver_brake_threshold_mps2)) {
    return absl::InvalidArgumentError(absl::StrCat("safety.driver_brake_threshold_mps2 (",
                                                   driver_brake_threshold_mps2, ") has to be < 0"));
  }
  if (!(driver_ttc_limit_s >= 0) || !std::isfinite(driver_ttc_limit_s)) {
    return absl::InvalidArgumentError(
        absl::StrCat("safety.driver_ttc_limit_s (", driver_ttc_limit_s, ") has to be >= 0"));
  }
  return absl::OkStatus();
}

policy::TruckCommand ApplySafetyEnvelope(const SafetyConfig& s, policy::AgentKind kind,
                                         double source_torque_nm, int gear, int num_gears,
                                         policy::TruckCommand cmd, EnvelopeClamps* clamps,
                                         const DriverContext* driver) {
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
  if (driver != nullptr && std::isfinite(source_torque_nm)) {
    const bool braking = driver->desired_accel_mps2 < s.driver_brake_threshold_mps2;
    const bool near = driver->closing_speed_mps > 0.0 &&
                      driver->gap_m < s.driver_ttc_limit_s * driver->closing_speed_mps;
    if ((braking || near) && t > source_torque_nm) {
      t = source_torque_nm;
      clamps->driver = true;
    }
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
