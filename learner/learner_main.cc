// rpl-learner --config FILE: the learner service as its own process (learner/learner_service.h).
// Prints "listening on HOST:PORT" (the PolicyService) and "metrics on HOST:PORT" on stdout once
// serving, then "published version N at update U" for every version. SIGINT / SIGTERM: the
// update in progress finishes, a checkpoint is written, the servers shut down, exit 0.
// Exit codes: 0 ok, 1 runtime error, 2 bad command line or config.
#include <signal.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <iostream>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "common/service_main.h"
#include "learner/learner_service.h"

namespace rpl::learner {
namespace {

constexpr char kUsage[] =
    "usage: rpl-learner --config FILE [--check-config]\n"
    "  Runs the learner service: replay service samples -> MPO updates -> PolicyService.\n"
    "  See deploy/config/learner.yaml for every setting.\n"
    "  --check-config   loads and validates the config, prints its summary, exits 0 (2: bad)\n";

int CheckConfig(const std::string& config_path) {
  auto config = LoadLearnerConfig(config_path);
  if (!config.ok()) {
    std::fprintf(stderr, "rpl-learner: %s\n", std::string(config.status().message()).c_str());
    return 2;
  }
  std::cout << "config ok: replay " << config->replay_address << ", listen "
            << config->listen_address << ", metrics " << config->metrics_address << ", out_dir "
            << config->out_dir << ", gRPC " << rpl::TlsSummary(config->tls)
            << (config->fleet.empty() ? "" : ", fleet " + config->fleet) << std::endl;
  return 0;
}

int Run(const std::string& config_path) {
  auto config = LoadLearnerConfig(config_path);
  if (!config.ok()) {
    std::fprintf(stderr, "rpl-learner: %s\n", std::string(config.status().message()).c_str());
    return 2;
  }

  StopOnSignal stop("rpl-learner", "stopping after the current update");

  LearnerCallbacks cb;
  cb.on_listening = [](const std::string& a) { std::cout << "listening on " << a << std::endl; };
  cb.on_metrics = [](const std::string& a) { std::cout << "metrics on " << a << std::endl; };
  cb.on_published = [](uint64_t version, int64_t update) {
    std::cout << "published version " << version << " at update " << update << std::endl;
  };
  cb.on_checkpoint = [](int64_t update) {
    std::fprintf(stderr, "rpl-learner: checkpoint at update %lld\n",
                 static_cast<long long>(update));
  };
  const absl::Status s = RunLearner(*config, stop.flag(), cb);
  if (!s.ok()) {
    std::fprintf(stderr, "rpl-learner: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace rpl::learner

int main(int argc, char** argv) {
  rpl::ServiceMain(argc, argv, "rpl-learner", rpl::learner::kUsage, {},
                   [](const rpl::ServiceArgs& args) {
                     return args.check_only ? rpl::learner::CheckConfig(args.config)
                                            : rpl::learner::Run(args.config);
                   });
}
