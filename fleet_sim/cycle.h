// Drive cycles: the lead vehicle's speed trace, uniformly sampled (the shipped cycles at 1 Hz)
// and linearly interpolated between samples.
#ifndef RPL_FLEET_SIM_CYCLE_H_
#define RPL_FLEET_SIM_CYCLE_H_

#include <algorithm>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace rpl::fleet_sim {

class DriveCycle {
 public:
  DriveCycle() = default;
  DriveCycle(std::string name, double sample_period_s, std::vector<double> speed_mps);

  const std::string& name() const { return name_; }
  double sample_period_s() const { return period_s_; }
  const std::vector<double>& speed_mps() const { return speed_mps_; }
  double duration_s() const { return period_s_ * (speed_mps_.size() - 1); }
  double max_speed_mps() const;
  // Trapezoidal integral of the trace, m.
  double DistanceM() const;

  // Speed at time t (linear interpolation; 0 before the start, the last sample after the end).
  double SpeedAt(double t_s) const {
    if (t_s <= 0.0) return speed_mps_.front();
    double x = t_s * inv_period_;
    size_t i = static_cast<size_t>(x);
    if (i + 1 >= speed_mps_.size()) return speed_mps_.back();
    double f = x - i;
    return speed_mps_[i] + f * (speed_mps_[i + 1] - speed_mps_[i]);
  }

  // This cycle followed by `next` (same sample period). When this one ends and `next` starts
  // at the same speed, the shared sample is kept once (FTP-75 + HUDDS = 1874 s + 1060 s).
  absl::StatusOr<DriveCycle> Then(const DriveCycle& next) const;
  // The same trace with its speed capped at `cap_mps`.
  DriveCycle Capped(double cap_mps, std::string name) const;

 private:
  std::string name_;
  double period_s_ = 1.0;
  double inv_period_ = 1.0;
  std::vector<double> speed_mps_;
};

// Reads a cycle CSV (columns time_s,speed_mps): time starts at 0 and rises in equal steps,
// speed >= 0. Errors name the file and line.
absl::StatusOr<DriveCycle> LoadCycleFile(const std::string& path);

// Names of the shipped cycles: every cycles/*.csv in the data directory by file stem, plus
// "wltc3b_hd" (the class-3b WLTC capped at the truck's governed road speed).
std::vector<std::string> KnownCycleNames();

// Resolves a cycle spec: NAME, a path to a CSV file, or several joined by '+'
// ("ftp75+hudds"). `max_road_speed_mps` is the cap of "wltc3b_hd". An unknown name gives
// NotFound listing the known names.
absl::StatusOr<DriveCycle> ResolveCycle(const std::string& spec, double max_road_speed_mps);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_CYCLE_H_
