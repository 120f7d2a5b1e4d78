// The rpl-replay process as a library: DDS experience ingest -> replay table -> gRPC
// ReplayService and Prometheus metrics, with periodic checkpoints and snapshots, until `stop`.
// replay/replay_main.cc parses the command line and calls RunReplay.
#ifndef RPL_REPLAY_REPLAY_PROCESS_H_
#define RPL_REPLAY_REPLAY_PROCESS_H_

#include <atomic>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "replay/replay_config.h"

namespace rpl::replay {

struct ReplayCallbacks {
  std::function<void(const std::string& address)> on_listening;  // the gRPC address
  std::function<void(const std::string& address)> on_metrics;    // the metrics address
};

// Restores the table (durability snapshot + log, else checkpoint.path, else empty), starts the
// ingest and the servers, snapshots and checkpoints every checkpoint.period_s, and once `stop`
// is set shuts down, takes a last snapshot and checkpoint and returns. InvalidArgument /
// NotFound: a stored file or setting cannot be used (rpl-replay exits 2); any other error:
// a runtime failure (exit 1). Messages go to stderr prefixed "rpl-replay: ".
absl::Status RunReplay(const ReplayConfig& config, const std::atomic<bool>* stop,
                       const ReplayCallbacks& callbacks = {});

}  // namespace rpl::replay

#endif  // RPL_REPLAY_REPLAY_PROCESS_H_
