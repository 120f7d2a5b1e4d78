// The transmission: gear ratios, final drive and driveline efficiency.
#ifndef RPL_FLEET_SIM_GEARBOX_H_
#define RPL_FLEET_SIM_GEARBOX_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"

namespace rpl::fleet_sim {

struct Gearbox {
  std::string path;
  std::vector<double> ratios;  // ratios[g - 1] for gear g = 1..N, engine speed / output speed
  double final_drive_ratio = 0.0;
  double efficiency = 0.9;

  int num_gears() const { return static_cast<int>(ratios.size()); }
  // Engine speed / wheel speed in gear g (1-based).
  double OverallRatio(int gear) const { return ratios[gear - 1] * final_drive_ratio; }
};

// Loads `config.gearbox` (columns gear,ratio; gears 1..N in order, ratios > 0 and strictly
// decreasing). A name without ".csv" is looked up as transmission/NAME.csv in the data
// directory. The final drive is config.final_drive_ratio when > 0, else the row of
// final_drive.csv (beside the gearbox file) whose transmission_file is the gearbox's file
// name. Errors name the file and line.
absl::StatusOr<Gearbox> LoadGearbox(const TransmissionConfig& config);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_GEARBOX_H_
