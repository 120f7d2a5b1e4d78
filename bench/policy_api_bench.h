// `rpl bench policy-api`: the policy service under a simulated fleet, on 127.0.0.1.
//   (a) check: `clients` vehicles each call CheckForUpdate once a second (each at its own
//       phase) for `check_seconds`; latency of each call, issue to response.
//   (b) rollout: `clients` vehicles each hold a WatchPolicies stream; the learner publishes a
//       new version (full weights) and each vehicle's time from the start of Publish() to
//       having that version verified (sha256 + parse + metadata checks, VerifyPolicyVersion as
//       the vehicle's PolicyClient does) is recorded. Verification runs on a pool of threads
//       (a real vehicle has its own CPU; here every vehicle shares this machine's cores).
// The vehicles are spread over `channels` gRPC channels, each its own TCP connection (a local
// subchannel pool per channel); channels == clients is one connection per vehicle, as a real
// fleet has. The server is the project's PolicyServer (synchronous gRPC server) over a
// PolicyStore in a temporary directory, holding an actor of the paper's size.
#ifndef RPL_BENCH_POLICY_API_BENCH_H_
#define RPL_BENCH_POLICY_API_BENCH_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace rpl::bench {

struct PolicyApiBenchOptions {
  int clients = 1000;
  // gRPC channels (TCP connections) the clients are spread over; 0: one per client.
  int channels = 0;
  double check_seconds = 10.0;
  double check_interval_s = 1.0;  // each client's period between CheckForUpdate calls
  int rollouts = 3;               // new versions published, one after the other
  int verify_threads = 0;         // 0: the machine's cores
  std::vector<int64_t> hidden_sizes = {256, 256, 256};
  // HTTP/2 settings of the clients' channels (0: gRPC's defaults): the stream window the
  // client offers (grpc.http2.lookahead_bytes) and the largest frame it accepts.
  int client_window_kb = 0;
  int client_max_frame_kb = 0;
  // Keep the versions in memory only (default: a store directory, each version written and
  // fsync'ed as the learner's store does).
  bool memory_store = false;
  bool run_check = true, run_rollout = true;

  absl::Status Validate() const;
};

absl::StatusOr<nlohmann::json> RunPolicyApiBench(const PolicyApiBenchOptions& options);

}  // namespace rpl::bench

#endif  // RPL_BENCH_POLICY_API_BENCH_H_
