// rpl-replay --config FILE: the replay service as its own process (replay/replay_process.h).
// Reads the fleet's experience stream from DDS into a replay table (restored from its
// checkpoint when the file exists), serves it over gRPC (ReplayService, health, reflection),
// checkpoints it every checkpoint.period_s and on SIGINT / SIGTERM, then exits 0. With
// durability.dir, every accepted chunk is also written to a write-ahead log there before it is
// acknowledged, and the checkpoints are snapshots in that directory: a restart (even after
// kill -9) recovers the table and the per-vehicle accounting from the newest snapshot plus the
// log. Prints "listening on HOST:PORT" on stdout once serving. Exit codes: 0 ok, 1 runtime
// error, 2 bad command line, config or stored file.
#include <cstdio>
#include <iostream>
#include <string>

#include "absl/status/status.h"
#include "common/service_main.h"
#include "replay/replay_config.h"
#include "replay/replay_process.h"

namespace rpl::replay {
namespace {

constexpr char kUsage[] =
    "usage: rpl-replay --config FILE [--check-config]\n"
    "  Runs the replay service: DDS experience ingest -> replay table -> gRPC ReplayService.\n"
    "  See deploy/config/replay.yaml for every setting.\n"
    "  --check-config   loads and validates the config, prints its summary, exits 0 (2: bad)\n";

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "rpl-replay: %s\n", std::string(s.message()).c_str());
  return absl::IsInvalidArgument(s) || absl::IsNotFound(s) ? 2 : 1;
}

int Main(const ServiceArgs& args) {
  auto config = LoadReplayConfig(args.config);
  if (!config.ok()) return Fail(config.status());
  if (args.check_only) {
    std::cout << "config ok: " << ReplayConfigSummary(*config) << std::endl;
    return 0;
  }
  StopOnSignal stop("rpl-replay", "shutting down");
  ReplayCallbacks cb;
  cb.on_listening = [](const std::string& a) { std::cout << "listening on " << a << std::endl; };
  cb.on_metrics = [](const std::string& a) { std::cout << "metrics on " << a << std::endl; };
  if (absl::Status s = RunReplay(*config, stop.flag(), cb); !s.ok()) return Fail(s);
  return 0;
}

}  // namespace
}  // namespace rpl::replay

int main(int argc, char** argv) {
  rpl::ServiceMain(argc, argv, "rpl-replay", rpl::replay::kUsage, {}, rpl::replay::Main);
}
