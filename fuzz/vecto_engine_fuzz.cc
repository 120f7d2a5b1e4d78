// VECTO engine data (fleet_sim/vecto_engine.h, EngineModel::Load with engine.format: vecto): a
// .vmap of scattered points, triangulated (fleet_sim/delaunay.h) and resampled, and a .vfld.
// The input is the .vmap, optionally followed by a line "--- full_load.vfld ---" and the .vfld
// (without it, the shipped generic engine's). idle_rpm and governed_rpm are the .vfld's first
// and last speeds, so that inputs get past that check. A loaded model answers queries over its
// whole speed range and beyond with finite numbers.
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "fleet_sim/engine.h"
#include "fleet_sim/vecto_engine.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string shipped_full_load = rpl::fuzz::ReadFileOrDie(
      rpl::fuzz::DataFile("engine/vecto_generic_40t_long_haul_truck.vfld"));
  const rpl::fuzz::Parts parts = rpl::fuzz::SplitAtMarker(
      std::string_view(reinterpret_cast<const char*>(data), size), "--- full_load.vfld ---");
  rpl::fleet_sim::EngineConfig config;
  config.format = "vecto";
  config.fuel_map = rpl::fuzz::WriteScratch("fuel_map.vmap", parts.first);
  config.full_load =
      rpl::fuzz::WriteScratch("full_load.vfld", parts.split ? parts.second : shipped_full_load);
  auto curve = rpl::fleet_sim::ReadVectoFullLoad(config.full_load);
  if (!curve.ok()) {
    rpl::fuzz::Explain(curve.status().ToString());
    rpl::fuzz::Check(!curve.status().message().empty(), "an error without a message");
    return 0;
  }
  config.idle_rpm = curve->front().rpm;
  config.governed_rpm = curve->back().rpm;
  auto engine = rpl::fleet_sim::EngineModel::Load(config);
  if (!engine.ok()) {
    rpl::fuzz::Explain(engine.status().ToString());
    rpl::fuzz::Check(!engine.status().message().empty(), "an error without a message");
    return 0;
  }
  const double lo = config.idle_rpm, hi = config.governed_rpm;
  for (int k = -1; k <= 11; ++k) {
    const double rpm = lo + (hi - lo) * k / 10.0;
    const double t_max = engine->MaxTorqueNm(rpm), t_mot = engine->MotoringTorqueNm(rpm);
    rpl::fuzz::Check(std::isfinite(t_max) && std::isfinite(t_mot), "a non-finite torque");
    for (int j = -1; j <= 11; ++j) {
      const double t = t_mot + (t_max - t_mot) * j / 10.0;
      rpl::fuzz::Check(std::isfinite(engine->FuelRateGPerS(rpm, t)), "a non-finite fuel rate");
    }
  }
  return 0;
}
