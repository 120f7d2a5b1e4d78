// `rpl bench sim`: vehicle-steps per second of the simulator with the source policy on one
// thread, for one truck and for a batch, measured with Google Benchmark.
#ifndef RPL_BENCH_SIM_BENCH_H_
#define RPL_BENCH_SIM_BENCH_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"

namespace rpl::bench {

struct BenchFigure {
  std::string name;
  int vehicles = 0;
  double steps_per_s = 0.0;  // vehicle-steps per second
  double ns_per_step = 0.0;  // per vehicle-step
  long iterations = 0;
};

// Runs the simulator benchmarks (`batch_sizes`, e.g. {1, 1024}) for at least `min_time_s`
// each, on FTP-75+HUDDS with lead-vehicle noise and the fuel-optimal source policy.
absl::StatusOr<std::vector<BenchFigure>> RunSimBench(const fleet_sim::SimConfig& config,
                                                     const std::vector<int>& batch_sizes,
                                                     double min_time_s);

}  // namespace rpl::bench

#endif  // RPL_BENCH_SIM_BENCH_H_
