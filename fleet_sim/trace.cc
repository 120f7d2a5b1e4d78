#include "fleet_sim/trace.h"

#include <cstdio>

#include "absl/strings/str_cat.h"
#include "fleet_sim/world.h"

namespace rpl::fleet_sim {

absl::Status TraceWriter::Open(const std::string& path) {
  path_ = path;
  out_.open(path, std::ios::trunc);
  if (!out_) return absl::InvalidArgumentError(absl::StrCat(path, ": cannot write the trace file"));
  out_ << "time_s,lead_speed_mps,ego_speed_mps,gap_m,a_des_mps2,a_e_mps2,gear,engine_rpm,"
          "engine_torque_nm,wheel_torque_nm,brake_torque_nm,fuel_rate_g_per_s,reward";
  for (int q = 0; q < kNumRewardTerms; ++q) out_ << ",term_" << RewardTermName(q);
  out_ << "\n";
  return absl::OkStatus();
}

void TraceWriter::Write(const Fleet& fleet, int i, double a_des_mps2, const StepOutputs& out) {
  char line[512];
  std::snprintf(line, sizeof(line), "%.1f,%.4f,%.4f,%.3f,%.4f,%.4f,%d,%.1f,%.2f,%.1f,%.1f,%.5f,%.6f",
                fleet.time_s(i), fleet.lead_speed_mps(i), fleet.speed_mps(i), fleet.gap_m(i),
                a_des_mps2, fleet.accel_mps2(i), fleet.gear(i), out.engine_rpm[i],
                out.engine_torque_nm[i], out.applied_torque_nm[i], out.brake_torque_nm[i],
                out.fuel_rate_g_per_s[i], out.reward[i]);
  out_ << line;
  for (int q = 0; q < kNumRewardTerms; ++q) {
    std::snprintf(line, sizeof(line), ",%.6f", out.terms[q][i]);
    out_ << line;
  }
  out_ << "\n";
}

absl::Status TraceWriter::Close() {
  out_.close();
  if (!out_) return absl::InternalError(absl::StrCat(path_, ": error writing the trace"));
  return absl::OkStatus();
}

}  // namespace rpl::fleet_sim
