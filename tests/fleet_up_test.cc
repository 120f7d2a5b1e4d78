// `rpl fleet up` as a user runs it: the whole system as processes on loopback, progress lines,
// an orderly stop on SIGINT (Ctrl-C) that leaves no process behind, and clear errors for a bad
// fleet config. The processes talk mutual TLS (the default) with certificates under OUT/certs.
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;

class FleetUpTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           absl::StrCat("fleet_up_", ::testing::UnitTest::GetInstance()->current_test_info()->name(),
                        "_", getpid());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    dds_config_ = testing_dds::UseLoopbackDdsConfig("fleet_up");
    domain_ = testing_dds::DomainIdForCurrentTest("fleet_up");
  }
  void TearDown() override {
    fs::remove(dds_config_);
    if (!HasFailure()) fs::remove_all(dir_);
  }
  fs::path dir_;
  std::string dds_config_;
  int domain_ = 0;
};

TEST_F(FleetUpTest, RunsTheSystemPrintsProgressAndStopsEveryProcessOnSigint) {
  const fs::path config = dir_ / "fleet.yaml";
  std::ofstream(config) << "agent: rpl\ndds:\n  domain_id: " << domain_ << "\n"
                        << "replay:\n  sequence_length: 16\n  rate_limiter:\n"
                        << "    min_size_to_sample: 16\n"
                        << "learner:\n  batch_transitions: 160\n  publish_every_updates: 5\n"
                        << "  mpo:\n    hidden_sizes: [16, 16]\n    num_samples: 4\n"
                        << "actor:\n  routes: [ftp75]\n  realtime_factor: 20\n";
  Child fleet;
  fleet.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--actors", "2",
               "--vehicles-per-actor", "2", "--out", (dir_ / "out").string(), "--progress-every",
               "1"},
              (dir_ / "fleet.err").string());
  const std::string running = fleet.WaitForLine("rpl fleet: running", absl::Seconds(90));
  ASSERT_NE(running, "") << ReadFile((dir_ / "fleet.err").string());
  // Progress lines carry the learner's and the vehicles' figures.
  std::string progress;
  const absl::Time deadline = absl::Now() + absl::Seconds(60);
  while (absl::Now() < deadline) {
    progress = fleet.ReadLine(absl::Seconds(5));
    if (progress.find("4 vehicles") != std::string::npos &&
        progress.find("version 0") == std::string::npos &&
        progress.find("learner: nan") == std::string::npos) {
      break;
    }
  }
  EXPECT_NE(progress.find("4 vehicles"), std::string::npos) << progress;
  EXPECT_NE(progress.find("learner: "), std::string::npos) << progress;

  auto info = nlohmann::json::parse(ReadFile((dir_ / "out" / "fleet.json").string()));
  std::vector<std::string> endpoints = {info["replay"]["metrics"], info["learner"]["metrics"]};
  for (const auto& a : info["actors"]) endpoints.push_back(a["metrics"]);
  ASSERT_EQ(endpoints.size(), 4u);
  for (const std::string& e : endpoints) EXPECT_TRUE(HttpGet(e, "/metrics").ok()) << e;
  // Signed end to end: the actors applied versions and rejected none for want of a signature.
  for (const auto& a : info["actors"]) {
    auto body = HttpGet(a["metrics"], "/metrics");
    ASSERT_TRUE(body.ok()) << body.status();
    const auto samples = ParseMetrics(*body);
    EXPECT_GT(FindMetric(samples, "rpl_actor_policy_version").value_or(0), 0.0);
    for (const char* reason : {"unsigned", "bad_signature", "unknown_key", "observation"}) {
      EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", reason}}), 0.0)
          << reason;
    }
  }
  // Every component runs the default state, eco_assist (the replay's rows hold 9 + 5 floats).
  for (const char* file : {"replay.yaml", "learner.yaml", "actor-a0.yaml", "actor-a1.yaml"}) {
    EXPECT_NE(ReadFile((dir_ / "out" / "config" / file).string()).find("observation: eco_assist"),
              std::string::npos)
        << file;
  }
  EXPECT_NE(ReadFile((dir_ / "out" / "logs" / "replay.err").string())
                .find("observation eco_assist (9 floats), sequences 16 x 14"),
            std::string::npos)
      << ReadFile((dir_ / "out" / "logs" / "replay.err").string());
  EXPECT_TRUE(fs::exists(dir_ / "out" / "keys" / "policy_signing_key.pem"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "learner" / "policy_versions" / "policy_v00000001.sig"));
  EXPECT_NE(ReadFile((dir_ / "out" / "config" / "actor-a0.yaml").string())
                .find("policy_signing_key.pub.pem"),
            std::string::npos);

  // The gRPC links run mutual TLS with the fleet's dev-mode certificates: the operator pair
  // fleet.json names passes the health check of both servers, a plaintext probe does not.
  ASSERT_TRUE(info.contains("tls")) << info.dump();
  EXPECT_EQ(info["tls"]["fleet"], "local");
  for (const std::string server : {info["replay"]["address"], info["learner"]["address"]}) {
    const std::string tls_probe =
        absl::StrCat(RPL_CLI, " health --grpc ", server, " --tls-ca ",
                     std::string(info["tls"]["ca"]), " --tls-cert ",
                     std::string(info["tls"]["cert"]), " --tls-key ",
                     std::string(info["tls"]["key"]), " >/dev/null 2>&1");
    EXPECT_EQ(std::system(tls_probe.c_str()), 0) << tls_probe;
    const std::string plain_probe =
        absl::StrCat(RPL_CLI, " health --timeout 2 --grpc ", server, " >/dev/null 2>&1");
    EXPECT_NE(std::system(plain_probe.c_str()), 0) << plain_probe;
  }
  EXPECT_NE(ReadFile((dir_ / "out" / "config" / "actor-a0.yaml").string()).find("actor-a0.crt"),
            std::string::npos);
  // Each actor records the version it applied in its own state dir, OUT/actors/<id>.
  for (const char* id : {"a0", "a1"}) {
    EXPECT_NE(ReadFile((dir_ / "out" / "config" / absl::StrCat("actor-", id, ".yaml")).string())
                  .find("state_dir: " + (dir_ / "out" / "actors" / id).string()),
              std::string::npos)
        << id;
    EXPECT_TRUE(fs::exists(dir_ / "out" / "actors" / id / "applied_policy.state")) << id;
  }

  fleet.Signal(SIGINT);
  EXPECT_EQ(fleet.Wait(absl::Seconds(120)), 0) << ReadFile((dir_ / "fleet.err").string());
  // Every process is gone, and the learner and replay checkpointed.
  for (const std::string& e : endpoints) {
    EXPECT_FALSE(HttpGet(e, "/metrics", absl::Seconds(1)).ok()) << e << " still serves";
  }
  EXPECT_TRUE(fs::exists(dir_ / "out" / "replay" / "table.ckpt"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "learner" / "checkpoint"));
  EXPECT_TRUE(fs::exists(dir_ / "out" / "logs" / "actor-a1.err"));
  // The replay ran durable by default: its write-ahead log directory holds what it accepted.
  std::error_code ec;
  EXPECT_FALSE(fs::is_empty(dir_ / "out" / "replay" / "data", ec)) << ec.message();
  EXPECT_FALSE(ec) << ec.message();
}

TEST_F(FleetUpTest, ABadFleetConfigIsAClearErrorAndStartsNothing) {
  const fs::path config = dir_ / "fleet.yaml";
  std::ofstream(config) << "agent: rpl\nlearner:\n  replay_address: 127.0.0.1:1\n";
  Child fleet;
  fleet.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--out",
               (dir_ / "out").string()},
              (dir_ / "fleet.err").string());
  EXPECT_EQ(fleet.Wait(absl::Seconds(20)), 2);
  const std::string err = ReadFile((dir_ / "fleet.err").string());
  EXPECT_NE(err.find("fleet.yaml:3: learner.replay_address: is set by the fleet"),
            std::string::npos)
      << err;

  std::ofstream(config, std::ios::trunc) << "agnet: rpl\n";
  Child typo;
  typo.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--out",
              (dir_ / "out").string()},
             (dir_ / "typo.err").string());
  EXPECT_EQ(typo.Wait(absl::Seconds(20)), 2);
  EXPECT_NE(ReadFile((dir_ / "typo.err").string()).find("fleet.yaml:1: agnet: unknown key"),
            std::string::npos)
      << ReadFile((dir_ / "typo.err").string());

  // The fleet writes the tls sections itself.
  std::ofstream(config, std::ios::trunc) << "actor:\n  tls:\n    insecure: true\n";
  Child tls;
  tls.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--out",
             (dir_ / "out").string()},
            (dir_ / "tls.err").string());
  EXPECT_EQ(tls.Wait(absl::Seconds(20)), 2);
  EXPECT_NE(ReadFile((dir_ / "tls.err").string()).find("fleet.yaml:2: actor.tls: is set by the fleet"),
            std::string::npos)
      << ReadFile((dir_ / "tls.err").string());

  // The state is the fleet's (one top-level observation for every component), and checked.
  std::ofstream(config, std::ios::trunc) << "actor:\n  sim:\n    observation: paper\n";
  Child obs;
  obs.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--out", (dir_ / "out").string()},
            (dir_ / "obs.err").string());
  EXPECT_EQ(obs.Wait(absl::Seconds(20)), 2);
  EXPECT_NE(ReadFile((dir_ / "obs.err").string())
                .find("fleet.yaml:3: actor.sim.observation: is set by the fleet"),
            std::string::npos)
      << ReadFile((dir_ / "obs.err").string());
  std::ofstream(config, std::ios::trunc) << "observation: radar\n";
  Child bad_obs;
  bad_obs.Spawn(
      {RPL_CLI, "fleet", "up", "--config", config.string(), "--out", (dir_ / "out").string()},
      (dir_ / "bad_obs.err").string());
  EXPECT_EQ(bad_obs.Wait(absl::Seconds(20)), 2);
  EXPECT_NE(ReadFile((dir_ / "bad_obs.err").string())
                .find("fleet.yaml:1: observation: 'radar' is neither eco_assist nor paper"),
            std::string::npos)
      << ReadFile((dir_ / "bad_obs.err").string());
}

TEST_F(FleetUpTest, AComponentThatCannotStartStopsTheFleetNamingIt) {
  // The learner's config section has a key rpl-learner rejects: the fleet stops the replay it
  // already started and names the learner and its log.
  const fs::path config = dir_ / "fleet.yaml";
  std::ofstream(config) << "dds:\n  domain_id: " << domain_ << "\nlearner:\n  batch_size: 5\n";
  Child fleet;
  fleet.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--out",
               (dir_ / "out").string()},
              (dir_ / "fleet.err").string());
  EXPECT_EQ(fleet.Wait(absl::Seconds(60)), 1);
  const std::string err = ReadFile((dir_ / "fleet.err").string());
  EXPECT_NE(err.find("learner exited"), std::string::npos) << err;
  EXPECT_NE(err.find("batch_size"), std::string::npos) << err;
}

}  // namespace
}  // namespace rpl
