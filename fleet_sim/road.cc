#include "fleet_sim/road.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/csv.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {

absl::StatusOr<RoadGrade> RoadGrade::Load(const std::string& path) {
  ASSIGN_OR_RETURN(CsvTable t, ReadNumericCsv(path, {"position_m", "grade_pct"}));
  std::vector<double> pos, grade;
  for (size_t r = 0; r < t.rows.size(); ++r) {
    double p = t.rows[r][0], g = t.rows[r][1];
    if (r == 0 && p != 0.0) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":2: position_m must start at 0"));
    }
    if (r > 0 && !(p > pos.back())) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", r + 2, ": position_m must be strictly increasing"));
    }
    if (!(std::abs(g) <= 30.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", r + 2, ": grade_pct ", g, " must be within [-30, 30]"));
    }
    pos.push_back(p);
    grade.push_back(g);
  }
  RoadGrade road;
  size_t n = static_cast<size_t>(std::ceil(pos.back() / kStepM)) + 1;
  size_t k = 0;
  for (size_t i = 0; i < n; ++i) {
    double s = i * kStepM;
    while (k + 1 < pos.size() && pos[k + 1] <= s) ++k;
    double g = grade[k];
    if (k + 1 < pos.size()) g += (grade[k + 1] - grade[k]) * (s - pos[k]) / (pos[k + 1] - pos[k]);
    double psi = std::atan(g / 100.0);
    road.sin_.push_back(std::sin(psi));
    road.cos_.push_back(std::cos(psi));
  }
  return road;
}

}  // namespace rpl::fleet_sim
