// The transmission files (fleet_sim/gearbox.h LoadGearbox): a gearbox CSV (gear,ratio; gears
// 1..N in order, ratios > 0 and decreasing) and final_drive.csv beside it
// (transmission_file,final_drive_ratio,note). The input is the gearbox file, optionally
// followed by a line "--- final_drive.csv ---" and the final-drive table (without it, the
// shipped table). A loaded gearbox has finite, positive overall ratios.
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "fleet_sim/gearbox.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string shipped_final_drive =
      rpl::fuzz::ReadFileOrDie(rpl::fuzz::DataFile("transmission/final_drive.csv"));
  const rpl::fuzz::Parts parts = rpl::fuzz::SplitAtMarker(
      std::string_view(reinterpret_cast<const char*>(data), size), "--- final_drive.csv ---");
  rpl::fleet_sim::TransmissionConfig config;
  // The shipped file's name, so that the shipped final-drive table has its row.
  config.gearbox = rpl::fuzz::WriteScratch("eaton_fuller_rtlo12610b.csv", parts.first);
  rpl::fuzz::WriteScratch("final_drive.csv", parts.split ? parts.second : shipped_final_drive);
  auto gearbox = rpl::fleet_sim::LoadGearbox(config);
  if (!gearbox.ok()) {
    rpl::fuzz::Explain(gearbox.status().ToString());
    rpl::fuzz::Check(!gearbox.status().message().empty(), "an error without a message");
    return 0;
  }
  rpl::fuzz::Check(gearbox->num_gears() >= 1, "a gearbox without gears");
  for (int g = 1; g <= gearbox->num_gears(); ++g) {
    const double r = gearbox->OverallRatio(g);
    rpl::fuzz::Check(std::isfinite(r) && r > 0.0, "a non-finite or non-positive ratio");
  }
  return 0;
}
