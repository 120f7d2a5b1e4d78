// Road grade as a function of position along the route. Flat unless a profile is loaded.
#ifndef RPL_FLEET_SIM_ROAD_H_
#define RPL_FLEET_SIM_ROAD_H_

#include <algorithm>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace rpl::fleet_sim {

class RoadGrade {
 public:
  // A flat road.
  RoadGrade() = default;

  // Reads a profile (columns position_m,grade_pct; position from 0, strictly increasing;
  // |grade| <= 30 %). Grade is linearly interpolated and held beyond the last point; it is
  // resampled every kStepM metres for O(1) look-ups. Errors name the file and line.
  static absl::StatusOr<RoadGrade> Load(const std::string& path);

  bool flat() const { return sin_.empty(); }
  // sin and cos of the grade angle at position s (m).
  void At(double s_m, double* sin_psi, double* cos_psi) const {
    if (sin_.empty()) {
      *sin_psi = 0.0;
      *cos_psi = 1.0;
      return;
    }
    double x = std::max(0.0, s_m) * (1.0 / kStepM);
    size_t i = static_cast<size_t>(x);
    if (i + 1 >= sin_.size()) {
      *sin_psi = sin_.back();
      *cos_psi = cos_.back();
      return;
    }
    double f = x - i;
    *sin_psi = sin_[i] + f * (sin_[i + 1] - sin_[i]);
    *cos_psi = cos_[i] + f * (cos_[i + 1] - cos_[i]);
  }

  static constexpr double kStepM = 5.0;

 private:
  std::vector<double> sin_, cos_;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_ROAD_H_
