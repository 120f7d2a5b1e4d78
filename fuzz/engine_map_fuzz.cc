// The engine maps (fleet_sim/engine.h EngineModel::Load): a fuel map CSV (rpm,torque_nm,
// fuel_g_per_s on a full rectangular grid) and a full-load curve CSV (rpm,max_torque_nm[,...]).
// The input is the fuel map, optionally followed by a line "--- full_load.csv ---" and the
// full-load curve (without it, the shipped curve). A loaded model answers queries over its
// whole speed range with finite numbers.
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "fleet_sim/engine.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string shipped_full_load =
      rpl::fuzz::ReadFileOrDie(rpl::fuzz::DataFile("engine/cat3126e_full_load.csv"));
  const rpl::fuzz::Parts parts = rpl::fuzz::SplitAtMarker(
      std::string_view(reinterpret_cast<const char*>(data), size), "--- full_load.csv ---");
  rpl::fleet_sim::EngineConfig config;
  config.fuel_map = rpl::fuzz::WriteScratch("fuel_map.csv", parts.first);
  config.full_load =
      rpl::fuzz::WriteScratch("full_load.csv", parts.split ? parts.second : shipped_full_load);
  auto engine = rpl::fleet_sim::EngineModel::Load(config);
  if (!engine.ok()) {
    rpl::fuzz::Explain(engine.status().ToString());
    rpl::fuzz::Check(!engine.status().message().empty(), "an error without a message");
    return 0;
  }
  for (double rpm = 0.0; rpm <= 3000.0; rpm += 250.0) {
    rpl::fuzz::Check(std::isfinite(engine->MaxTorqueNm(rpm)), "a non-finite full-load torque");
  }
  return 0;
}
