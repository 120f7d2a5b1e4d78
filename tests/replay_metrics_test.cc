// rpl-replay's Prometheus endpoint, scraped by a real Prometheus server: per-vehicle step
// accounting and rejects by reason, as an operator's dashboard would read them.
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include "absl/strings/str_cat.h"
#include "actor/experience_writer.h"
#include "common/metrics.h"
#include "replay/replay_client.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"
#include "tests/prometheus_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;
using testing_prometheus::PrometheusServer;

actor::ExperienceStepRecord Step(int t) {
  actor::ExperienceStepRecord s;
  // rpl-replay's default state: the RPL agent's eco_assist observation (9 floats).
  for (int k = 0; k < 9; ++k) s.observation.push_back(0.01f * t + k);
  s.action_torque = 0.01f;
  s.action_gear = 1;
  s.log_prob = -0.5f;
  s.reward = -0.1f;
  s.reward_terms = {0.1f, 0.1f, 0.1f, 0.1f, 0.1f};
  return s;
}

TEST(ReplayMetricsTest, PrometheusScrapesPerVehicleAccountingAndRejects) {
  const fs::path dir = fs::path(::testing::TempDir()) / absl::StrCat("replay_metrics_", getpid());
  fs::create_directories(dir);
  const std::string dds_config = testing_dds::UseLoopbackDdsConfig("replay_metrics");
  const int domain = testing_dds::DomainIdForCurrentTest("replay_metrics");
  const fs::path config = dir / "replay.yaml";
  std::ofstream(config) << "listen_address: 127.0.0.1:0\nmetrics_address: 127.0.0.1:0\n"
                        << "dds:\n  domain_id: " << domain << "\n  topic: metrics_test\n"
                        << "agent: rpl\nsequence_length: 4\ntable:\n  max_size: 1000\n";
  Child replay;
  replay.Spawn({RPL_REPLAY, "--config", config.string()}, (dir / "replay.err").string());
  const std::string address = replay.WaitForLine("listening on ", absl::Seconds(10));
  ASSERT_NE(address, "") << ReadFile((dir / "replay.err").string());
  const std::string metrics = replay.WaitForLine("metrics on ", absl::Seconds(5));
  ASSERT_NE(metrics, "") << ReadFile((dir / "replay.err").string());

  auto writer = actor::ExperienceWriter::Create(
      {.domain_id = domain, .topic = "metrics_test", .chunk_steps = 5});
  ASSERT_TRUE(writer.ok()) << writer.status();
  for (int t = 0; t < 20; ++t) {
    ASSERT_TRUE((*writer)->Add("truck-1", 0, 1, Step(t)).ok());
    if (t < 10) {
      ASSERT_TRUE((*writer)->Add("truck-2", 0, 1, Step(t)).ok());
    }
  }
  actor::ExperienceChunkRecord bad{"truck-3", 0, 0, 1, {Step(0)}};
  bad.steps[0].reward = std::numeric_limits<float>::quiet_NaN();
  ASSERT_TRUE((*writer)->WriteChunk(bad).ok());
  ASSERT_TRUE((*writer)->Flush().ok());
  ASSERT_TRUE((*writer)->WaitForAcks(absl::Seconds(10)).ok());

  // A malformed request (a sequence length the table does not have) is refused and counted.
  auto client = replay::ReplayClient::Create({.server_address = address});
  ASSERT_TRUE(client.ok()) << client.status();
  ASSERT_TRUE((*client)->StartSampling(7 * 5, 7).ok());
  EXPECT_TRUE(absl::IsInvalidArgument((*client)->Next().status()));

  auto prom = PrometheusServer::Start({{"replay", metrics}}, dir / "prometheus");
  ASSERT_NE(prom, nullptr);
  nlohmann::json steps =
      prom->WaitForSeries("rpl_replay_vehicle_steps_accepted_total", 2, absl::Seconds(30));
  ASSERT_EQ(steps.size(), 2u) << steps.dump();
  std::map<std::string, double> by_vehicle;
  for (const auto& s : steps) by_vehicle[s["metric"]["vehicle"]] = PrometheusServer::Value(s);
  EXPECT_EQ(by_vehicle["truck-1"], 20);
  EXPECT_EQ(by_vehicle["truck-2"], 10);
  nlohmann::json rejects =
      prom->WaitForSeries("rpl_replay_rejects_total{reason=\"non_finite\"} > 0", 1,
                          absl::Seconds(10));
  ASSERT_EQ(rejects.size(), 1u) << rejects.dump();
  EXPECT_EQ(PrometheusServer::Value(rejects[0]), 1);
  auto missing = prom->Query("sum(rpl_replay_vehicle_missing_steps_total)");
  ASSERT_TRUE(missing.ok()) << missing.status();
  ASSERT_EQ(missing->size(), 1u);
  EXPECT_EQ(PrometheusServer::Value((*missing)[0]), 0);
  nlohmann::json refused = prom->WaitForSeries(
      "rpl_replay_grpc_requests_total{method=\"Sample\",code=\"INVALID_ARGUMENT\"}", 1,
      absl::Seconds(10));
  ASSERT_EQ(refused.size(), 1u) << refused.dump();
  EXPECT_EQ(PrometheusServer::Value(refused[0]), 1);
  auto up = prom->Query("up{job=\"replay\"}");
  ASSERT_TRUE(up.ok());
  ASSERT_EQ(up->size(), 1u);
  EXPECT_EQ(PrometheusServer::Value((*up)[0]), 1);

  writer->reset();
  replay.Signal(SIGTERM);
  EXPECT_EQ(replay.Wait(absl::Seconds(10)), 0) << ReadFile((dir / "replay.err").string());
  fs::remove(dds_config);
}

}  // namespace
}  // namespace rpl
