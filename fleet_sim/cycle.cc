#include "fleet_sim/cycle.h"

#include <cmath>
#include <filesystem>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "common/csv.h"
#include "common/data_dir.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {

constexpr char kCappedWltc[] = "wltc3b_hd";

DriveCycle::DriveCycle(std::string name, double sample_period_s, std::vector<double> speed_mps)
    : name_(std::move(name)),
      period_s_(sample_period_s),
      inv_period_(1.0 / sample_period_s),
      speed_mps_(std::move(speed_mps)) {}

double DriveCycle::max_speed_mps() const {
  return *std::max_element(speed_mps_.begin(), speed_mps_.end());
}

double DriveCycle::DistanceM() const {
  double d = 0.0;
  for (size_t i = 1; i < speed_mps_.size(); ++i) {
    d += 0.5 * (speed_mps_[i - 1] + speed_mps_[i]) * period_s_;
  }
  return d;
}

absl::StatusOr<DriveCycle> DriveCycle::Then(const DriveCycle& next) const {
  if (std::abs(next.period_s_ - period_s_) > 1e-9) {
    return absl::InvalidArgumentError(absl::StrCat("cannot join cycles '", name_, "' and '",
                                                   next.name_, "' with sample periods ", period_s_,
                                                   " s and ", next.period_s_, " s"));
  }
  std::vector<double> v = speed_mps_;
  size_t skip = std::abs(v.back() - next.speed_mps_.front()) < 1e-9 ? 1 : 0;
  v.insert(v.end(), next.speed_mps_.begin() + skip, next.speed_mps_.end());
  return DriveCycle(absl::StrCat(name_, "+", next.name_), period_s_, std::move(v));
}

DriveCycle DriveCycle::Capped(double cap_mps, std::string name) const {
  std::vector<double> v = speed_mps_;
  for (double& x : v) x = std::min(x, cap_mps);
  return DriveCycle(std::move(name), period_s_, std::move(v));
}

absl::StatusOr<DriveCycle> LoadCycleFile(const std::string& path) {
  ASSIGN_OR_RETURN(CsvTable t, ReadNumericCsv(path, {"time_s", "speed_mps"}));
  if (t.rows.size() < 2) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": a cycle needs at least 2 samples"));
  }
  if (t.rows[0][0] != 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ":2: time_s must start at 0, got ", t.rows[0][0]));
  }
  const double period = t.rows[1][0] - t.rows[0][0];
  std::vector<double> v;
  for (size_t r = 0; r < t.rows.size(); ++r) {
    double time = t.rows[r][0], speed = t.rows[r][1];
    if (r > 0 && !(std::abs(time - t.rows[r - 1][0] - period) <= 1e-6 * period && period > 0)) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", r + 2, ": time_s ", time,
                                                     " breaks the uniform sample period of ",
                                                     period, " s"));
    }
    if (!(speed >= 0.0) || speed > 100.0) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", r + 2, ": speed_mps ", speed, " must be in [0, 100] m/s"));
    }
    v.push_back(speed);
  }
  return DriveCycle(std::filesystem::path(path).stem().string(), period, std::move(v));
}

std::vector<std::string> KnownCycleNames() {
  namespace fs = std::filesystem;
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::path(DataDir()) / "cycles", ec)) {
    if (e.path().extension() == ".csv") names.push_back(e.path().stem().string());
  }
  names.push_back(kCappedWltc);
  std::sort(names.begin(), names.end());
  return names;
}

namespace {

absl::StatusOr<DriveCycle> ResolveOne(const std::string& part, double max_road_speed_mps) {
  if (part == kCappedWltc) {
    ASSIGN_OR_RETURN(DriveCycle c, ResolveOne("wltc_class3b", max_road_speed_mps));
    return c.Capped(max_road_speed_mps, kCappedWltc);
  }
  bool looks_like_path = absl::StrContains(part, "/") || absl::EndsWith(part, ".csv");
  if (looks_like_path) return LoadCycleFile(part);
  std::string in_data = ResolveDataPath(absl::StrCat("cycles/", part, ".csv"));
  if (!std::filesystem::exists(in_data)) {
    return absl::NotFoundError(absl::StrCat("unknown cycle '", part, "': known cycles are ",
                                            absl::StrJoin(KnownCycleNames(), ", "),
                                            ", or give a path to a time_s,speed_mps CSV file"));
  }
  return LoadCycleFile(in_data);
}

}  // namespace

absl::StatusOr<DriveCycle> ResolveCycle(const std::string& spec, double max_road_speed_mps) {
  std::vector<std::string> parts = absl::StrSplit(spec, '+');
  if (spec.empty()) return absl::InvalidArgumentError("empty cycle name");
  DriveCycle cycle;
  for (size_t i = 0; i < parts.size(); ++i) {
    if (parts[i].empty()) {
      return absl::InvalidArgumentError(absl::StrCat("cycle '", spec, "' has an empty part"));
    }
    ASSIGN_OR_RETURN(DriveCycle c, ResolveOne(parts[i], max_road_speed_mps));
    if (i == 0) {
      cycle = std::move(c);
    } else {
      ASSIGN_OR_RETURN(cycle, cycle.Then(c));
    }
  }
  return cycle;
}

}  // namespace rpl::fleet_sim
