// `rpl bench fleet`: the actors' experience throughput as deployed, in processes on this
// machine. The bench starts rpl-replay (its own DDS domain, no rate limit, a table that evicts
// its oldest sequences, no checkpoint), a PolicyServer in this process on 127.0.0.1:0 that
// publishes one RPL policy (hidden sizes `hidden_sizes`, residual_active), then `actors`
// rpl-actor processes of `vehicles_per_actor` trucks each (realtime_factor 0, routes
// ftp75+hudds, lead noise on, no evaluation drives). Once every actor has applied policy
// version 1 (so every measured step runs the residual's forward pass) it warms up for
// `warmup_seconds`, then measures for `seconds` from the processes' Prometheus endpoints:
//   vehicle_steps_per_s        sum over the actors of rpl_vehicle_steps_total deltas / elapsed
//   ingest_transitions_per_s   rpl_replay_steps_accepted_total delta / elapsed
//   actor_cpu_cores, replay_cpu_cores   utime + stime deltas from /proc/PID/stat / elapsed
// At the end the actors get SIGINT (they flush their experience and print
// `final VEHICLE steps S experience_steps E episodes N`); each vehicle's E is compared with the
// replay's rpl_replay_vehicle_steps_accepted_total{vehicle}: lost_steps (written, never
// accepted), missing_steps and duplicate_steps (the replay's counters). Every child is stopped
// and reaped and the temporary directory removed before returning.
#ifndef RPL_BENCH_FLEET_BENCH_H_
#define RPL_BENCH_FLEET_BENCH_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace rpl::bench {

struct FleetBenchOptions {
  int actors = 2;               // rpl-actor processes
  int vehicles_per_actor = 64;  // trucks per actor (one batched fleet, one forward pass a step)
  std::vector<int64_t> hidden_sizes = {256, 256, 256};  // the published actor network
  int chunk_steps = 25;          // steps per DDS experience chunk (the actor's default)
  double warmup_seconds = 3.0;   // after every actor applied version 1
  double seconds = 10.0;         // measured
  int64_t table_max_size = 100'000;  // sequences the replay holds (the oldest are evicted)
  uint64_t seed = 1;
  // Where rpl-replay and rpl-actor are (empty: FindBinary's search, common/find_binary.h).
  std::string bin_dir;
  // DDS domain id; 0: one picked from the process id in 1..229.
  int domain_id = 0;
  // Cyclone configuration; empty: a loopback-only one written to a temporary file
  // (tests/dds_test_util.h's).
  std::string dds_config;

  absl::Status Validate() const;
};

// Runs the fleet and returns the figures (units in the names).
absl::StatusOr<nlohmann::json> RunFleetBench(const FleetBenchOptions& options);

}  // namespace rpl::bench

#endif  // RPL_BENCH_FLEET_BENCH_H_
