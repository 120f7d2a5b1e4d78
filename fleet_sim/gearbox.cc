#include "fleet_sim/gearbox.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/csv.h"
#include "common/data_dir.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {
namespace {

// Upper bounds of a plausible gear ratio and final drive (trucks: about 0.7..15 and 2..7): a
// larger one makes engine speeds overflow to infinity in the simulation.
constexpr double kMaxGearRatio = 100.0;
constexpr double kMaxFinalDriveRatio = 100.0;

// final_drive.csv has text columns: transmission_file,final_drive_ratio,note.
absl::StatusOr<double> LookUpFinalDrive(const std::string& table_path,
                                        const std::string& gearbox_file) {
  std::ifstream in(table_path);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat(table_path, ": cannot open file (needed for the final drive of ", gearbox_file,
                     "; or set transmission.final_drive_ratio)"));
  }
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header = SplitCsvLine(line);
  if (header.size() < 2 || header[0] != "transmission_file" || header[1] != "final_drive_ratio") {
    return absl::InvalidArgumentError(absl::StrCat(
        table_path, ":1: header must start with 'transmission_file,final_drive_ratio'"));
  }
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    std::vector<std::string> cells = SplitCsvLine(line);
    if (cells.size() < 2 || cells[0] != gearbox_file) continue;
    char* end = nullptr;
    errno = 0;
    double ratio = std::strtod(cells[1].c_str(), &end);
    if (cells[1].empty() || *end != '\0' || !(ratio > 0.0) || !std::isfinite(ratio)) {
      return absl::InvalidArgumentError(absl::StrCat(table_path, ":", line_no,
                                                     ": final_drive_ratio '", cells[1],
                                                     "' is not a positive number"));
    }
    if (ratio > kMaxFinalDriveRatio) {
      return absl::InvalidArgumentError(absl::StrCat(table_path, ":", line_no,
                                                     ": final_drive_ratio ", ratio,
                                                     " must be <= ", kMaxFinalDriveRatio));
    }
    return ratio;
  }
  return absl::NotFoundError(absl::StrCat(table_path, ": no final drive for '", gearbox_file,
                                          "'; set transmission.final_drive_ratio"));
}

}  // namespace

absl::StatusOr<Gearbox> LoadGearbox(const TransmissionConfig& config) {
  std::string name = config.gearbox;
  const bool bare_name = !absl::EndsWith(name, ".csv");
  if (bare_name) name = absl::StrCat("transmission/", name, ".csv");
  Gearbox gb;
  gb.path = ResolveDataPath(name);
  if (bare_name && !std::filesystem::exists(gb.path)) {
    std::vector<std::string> known;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator(
             std::filesystem::path(DataDir()) / "transmission", ec)) {
      std::string stem = e.path().stem().string();
      if (e.path().extension() == ".csv" && stem != "final_drive") known.push_back(stem);
    }
    std::sort(known.begin(), known.end());
    return absl::NotFoundError(absl::StrCat("unknown gearbox '", config.gearbox,
                                            "': known gearboxes are ", absl::StrJoin(known, ", "),
                                            ", or give a path to a gear,ratio CSV file"));
  }
  gb.efficiency = config.driveline_efficiency;
  ASSIGN_OR_RETURN(CsvTable t, ReadNumericCsv(gb.path, {"gear", "ratio"}));
  for (size_t r = 0; r < t.rows.size(); ++r) {
    double gear = t.rows[r][0], ratio = t.rows[r][1];
    if (gear != static_cast<double>(r + 1)) {
      return absl::InvalidArgumentError(absl::StrCat(gb.path, ":", r + 2, ": gear must be ", r + 1,
                                                     " (gears numbered 1..N in order), got ",
                                                     gear));
    }
    if (!(ratio > 0.0) || (!gb.ratios.empty() && ratio >= gb.ratios.back())) {
      return absl::InvalidArgumentError(absl::StrCat(gb.path, ":", r + 2, ": ratio ", ratio,
                                                     " must be > 0 and below the previous gear's"));
    }
    if (ratio > kMaxGearRatio) {
      return absl::InvalidArgumentError(absl::StrCat(gb.path, ":", r + 2, ": ratio ", ratio,
                                                     " must be <= ", kMaxGearRatio));
    }
    gb.ratios.push_back(ratio);
  }
  if (config.final_drive_ratio > kMaxFinalDriveRatio) {
    return absl::InvalidArgumentError(absl::StrCat("transmission.final_drive_ratio (",
                                                   config.final_drive_ratio, ") must be <= ",
                                                   kMaxFinalDriveRatio));
  }
  if (config.final_drive_ratio > 0.0) {
    gb.final_drive_ratio = config.final_drive_ratio;
  } else {
    std::filesystem::path p(gb.path);
    std::string table = (p.parent_path() / "final_drive.csv").string();
    ASSIGN_OR_RETURN(gb.final_drive_ratio, LookUpFinalDrive(table, p.filename().string()));
  }
  return gb;
}

}  // namespace rpl::fleet_sim
