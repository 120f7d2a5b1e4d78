// rpl-actor --config FILE: a group of simulated trucks as its own process (actor/actor.h).
// Drives until max_episodes per vehicle or SIGINT / SIGTERM, flushes its experience, exits 0.
// Exit codes: 0 ok or clean stop, 1 runtime error, 2 bad command line or config.
#include <signal.h>
#include <time.h>

#include <atomic>
#include <cstdio>
#include <iostream>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "actor/actor.h"
#include "common/service_main.h"

namespace rpl::actor {
namespace {

constexpr char kUsage[] =
    "usage: rpl-actor --config FILE [--actor-id ID] [--state-dir DIR] [--check-config]\n"
    "  Runs a group of simulated trucks: drives them on the source policy plus the policy the\n"
    "  learner publishes, writes their experience to DDS, serves Prometheus metrics.\n"
    "  See deploy/config/actor.yaml for every setting.\n"
    "  --actor-id ID    overrides the config's actor_id (auto: this host's name)\n"
    "  --state-dir DIR  overrides the config's state_dir: the last applied policy version is\n"
    "                   kept there and driven again after a restart\n"
    "  --check-config   loads and validates the config, prints its summary, exits 0 (2: bad)\n";

int Run(const std::string& config_path, const std::string& actor_id, const std::string& state_dir,
        bool check_only) {
  auto config = LoadActorConfig(config_path);
  if (config.ok() && !actor_id.empty()) {
    auto id = ResolveActorId(actor_id);
    if (!id.ok()) {
      config = id.status();
    } else {
      config->actor_id = *id;
      if (absl::Status s = config->Validate(); !s.ok()) {
        config = absl::InvalidArgumentError(absl::StrCat("--actor-id: ", s.message()));
      }
    }
  }
  if (config.ok() && !state_dir.empty()) {
    config->state_dir = state_dir;
    if (absl::Status s = config->Validate(); !s.ok()) {
      config = absl::InvalidArgumentError(absl::StrCat("--state-dir: ", s.message()));
    }
  }
  if (!config.ok()) {
    std::fprintf(stderr, "rpl-actor: %s\n", std::string(config.status().message()).c_str());
    return 2;
  }
  if (check_only) {
    std::cout << "config ok: " << ActorConfigSummary(*config) << std::endl;
    return 0;
  }
  std::fprintf(stderr, "rpl-actor: %s\n", ActorConfigSummary(*config).c_str());

  StopOnSignal stop("rpl-actor", "stopping");
  absl::Status s = RunActor(*config, stop.flag(),
                            [](const std::string& line) { std::cout << line << std::endl; });
  if (!s.ok()) {
    std::fprintf(stderr, "rpl-actor: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace rpl::actor

int main(int argc, char** argv) {
  rpl::ServiceMain(argc, argv, "rpl-actor", rpl::actor::kUsage, {"actor-id", "state-dir"},
                   [](const rpl::ServiceArgs& args) {
                     auto id = args.values.find("actor-id");
                     auto state = args.values.find("state-dir");
                     return rpl::actor::Run(args.config,
                                            id == args.values.end() ? "" : id->second,
                                            state == args.values.end() ? "" : state->second,
                                            args.check_only);
                   });
}
