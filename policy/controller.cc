#include "policy/controller.h"

#include "absl/strings/str_cat.h"

namespace rpl::policy {

const char* AgentKindName(AgentKind kind) { return kind == AgentKind::kRl ? "rl" : "rpl"; }

absl::StatusOr<AgentKind> ParseAgentKind(const std::string& name) {
  if (name == "rl") return AgentKind::kRl;
  if (name == "rpl") return AgentKind::kRpl;
  return absl::InvalidArgumentError(absl::StrCat("agent '", name, "' must be 'rl' or 'rpl'"));
}

const char* ObservationModeName(ObservationMode mode) {
  return mode == ObservationMode::kPaper ? "paper" : "eco_assist";
}

absl::StatusOr<ObservationMode> ParseObservationMode(const std::string& name) {
  if (name == "paper") return ObservationMode::kPaper;
  if (name == "eco_assist") return ObservationMode::kEcoAssist;
  return absl::InvalidArgumentError(
      absl::StrCat("observation '", name, "' must be 'paper' or 'eco_assist'"));
}

absl::StatusOr<ObservationMode> ObservationModeForSize(AgentKind kind, int size) {
  for (ObservationMode m : {ObservationMode::kPaper, ObservationMode::kEcoAssist}) {
    if (ObservationSize(kind, m) == size) return m;
  }
  return absl::InvalidArgumentError(
      absl::StrCat(size, " inputs fit no ", AgentKindName(kind), " state (",
                   ObservationSize(kind, ObservationMode::kPaper), ": paper, ",
                   ObservationSize(kind, ObservationMode::kEcoAssist), ": eco_assist)"));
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
  if (decision_steps < 1 || decision_steps > kMaxDecisionSteps) {
    return absl::InvalidArgumentError(absl::StrCat("controller.decision_steps (", decision_steps,
                                                   ") must be in [1, ", kMaxDecisionSteps, "]"));
  }
  return absl::OkStatus();
}

}  // namespace rpl::policy
