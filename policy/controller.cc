#include "policy/controller.h"

#include "absl/strings/str_cat.h"

namespace rpl::policy {

const char* AgentKindName(AgentKind kind) { return kind == AgentKind::kRl ? "rl" : "rpl"; }

absl::StatusOr<AgentKind> ParseAgentKind(const std::string& name) {
  if (name == "rl") return AgentKind::kRl;
  if (name == "rpl") return AgentKind::kRpl;
  return absl::InvalidArgumentError(absl::StrCat("agent '", name, "' must be 'rl' or 'rpl'"));
}

absl::Status ControllerConfig::Validate() const {
  auto positive = [](const char* field, double v) {
    return v > 0.0 ? absl::OkStatus()
                   : absl::InvalidArgumentError(absl::StrCat(field, " (", v, ") must be > 0"));
  };
  for (auto s : {positive("controller.rl_torque_scale_nm", rl_torque_scale_nm),
                 positive("controller.rpl_torque_scale_nm", rpl_torque_scale_nm),
                 positive("controller.speed_scale_mps", speed_scale_mps),
                 positive("controller.accel_scale_mps2", accel_scale_mps2),
                 positive("controller.source_torque_scale_nm", source_torque_scale_nm)}) {
    if (!s.ok()) return s;
  }
  if (num_gears < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("controller.num_gears (", num_gears, ") must be >= 2"));
  }
  return absl::OkStatus();
}

}  // namespace rpl::policy
