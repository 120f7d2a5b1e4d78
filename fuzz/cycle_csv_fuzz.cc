// A drive-cycle CSV (fleet_sim/cycle.h LoadCycleFile; common/csv.h ReadNumericCsv underneath):
// columns time_s,speed_mps, time from 0 in equal steps, speed >= 0. Any input gives a cycle
// or a clear error; a loaded cycle answers speed queries anywhere on and past its trace.
#include <cstddef>
#include <cstdint>

#include "fleet_sim/cycle.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rpl::fuzz::WriteScratch(
      "cycle.csv", std::string_view(reinterpret_cast<const char*>(data), size));
  auto cycle = rpl::fleet_sim::LoadCycleFile(path);
  if (!cycle.ok()) {
    rpl::fuzz::Explain(cycle.status().ToString());
    rpl::fuzz::Check(!cycle.status().message().empty(), "an error without a message");
    return 0;
  }
  const double d = cycle->duration_s();
  for (double t : {0.0, 0.5 * d, d, d + 1.0}) {
    rpl::fuzz::Check(cycle->SpeedAt(t) >= 0.0, "a negative speed");
  }
  return 0;
}
