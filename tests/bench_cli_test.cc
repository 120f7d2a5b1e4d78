// Smoke tests of `rpl bench replay`, `rpl bench policy-api` and `rpl bench fleet` at tiny sizes: they run, clean
// up and print sane figures with the expected names. Their speed is not checked here (the
// figures are the commands' job, docs/benchmarks.md).
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <string>

#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace {

struct Result {
  int exit_code;
  std::string out;  // stdout
};

Result Rpl(const std::string& args) {
  const std::string cmd = std::string(RPL_CLI) + " " + args;
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

double Num(const nlohmann::json& j, const char* key) {
  EXPECT_TRUE(j.contains(key)) << key;
  return j.contains(key) ? j[key].get<double>() : -1.0;
}

TEST(BenchCliTest, ReplayPrintsIngestDdsperfAndSampleFigures) {
  const Result r = Rpl(
      "bench replay --json --publishers 1 --vehicles 2 --chunk-steps 50 --seconds 1 "
      "--ddsperf-seconds 1 --sample-seconds 0.5 --batch-transitions 256");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["benchmark"], "replay");
  EXPECT_EQ(Num(j, "publishers"), 1);
  EXPECT_EQ(Num(j, "chunk_steps"), 50);
  EXPECT_GT(Num(j, "ingest_transitions_per_s"), 0);
  EXPECT_GT(Num(j, "ingest_chunks_per_s"), 0);
  EXPECT_GT(Num(j, "steps_accepted"), 0);
  EXPECT_EQ(Num(j, "steps_accepted"), Num(j, "steps_written"));
  EXPECT_EQ(Num(j, "missing_steps"), 0);
  EXPECT_EQ(Num(j, "duplicate_steps"), 0);
  EXPECT_EQ(Num(j, "lost_steps"), 0);
  EXPECT_EQ(Num(j, "chunks_rejected"), 0);
  if (access("/usr/bin/ddsperf", X_OK) == 0) {
    EXPECT_GT(Num(j, "ddsperf_samples_per_s"), 0);
    EXPECT_EQ(Num(j, "ddsperf_sample_bytes"), 412);
  }
  EXPECT_GT(Num(j, "sample_batches_per_s"), 0);
  EXPECT_GT(Num(j, "sample_transitions_per_s"), 0);
  EXPECT_GT(Num(j, "sample_batch_mb"), 0);
}

TEST(BenchCliTest, PolicyApiPrintsCheckAndRolloutFigures) {
  const Result r = Rpl("bench policy-api --json --clients 20 --seconds 1 --rollouts 1");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["benchmark"], "policy-api");
  EXPECT_EQ(Num(j, "clients"), 20);
  EXPECT_EQ(Num(j, "channels"), 20);
  EXPECT_GE(Num(j, "check_calls"), 20);
  EXPECT_EQ(Num(j, "check_errors"), 0);
  EXPECT_GT(Num(j, "check_p50_ms"), 0);
  EXPECT_GE(Num(j, "check_p99_ms"), Num(j, "check_p50_ms"));
  EXPECT_EQ(Num(j, "rollout_clients"), 20);
  EXPECT_EQ(Num(j, "rollout_verified"), 20);
  EXPECT_EQ(Num(j, "rollout_failed"), 0);
  EXPECT_EQ(Num(j, "rollout_missing"), 0);
  EXPECT_GT(Num(j, "rollout_p50_s"), 0);
  EXPECT_GE(Num(j, "rollout_p99_s"), Num(j, "rollout_p50_s"));
  EXPECT_GT(Num(j, "weights_bytes"), 100000);  // the paper's 3x256 actor
}

TEST(BenchCliTest, FleetPrintsRatesCpuAndNoLoss) {
  const Result r = Rpl(
      "bench fleet --json --actors 1 --vehicles-per-actor 2 --hidden 16,16 --warmup-seconds 0.5 "
      "--seconds 1");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["benchmark"], "fleet");
  EXPECT_EQ(Num(j, "actors"), 1);
  EXPECT_EQ(Num(j, "vehicles_per_actor"), 2);
  EXPECT_EQ(j["actor_hidden_sizes"], nlohmann::json::array({16, 16}));
  EXPECT_GT(Num(j, "chunk_steps"), 0);
  EXPECT_GT(Num(j, "seconds"), 0.5);
  EXPECT_GT(Num(j, "vehicle_steps_per_s"), 0);
  ASSERT_TRUE(j.contains("vehicle_steps_per_s_per_actor"));
  ASSERT_EQ(j["vehicle_steps_per_s_per_actor"].size(), 1u);
  EXPECT_GT(j["vehicle_steps_per_s_per_actor"][0].get<double>(), 0);
  EXPECT_GT(Num(j, "ingest_transitions_per_s"), 0);
  EXPECT_GT(Num(j, "actor_cpu_cores"), 0);
  EXPECT_GE(Num(j, "replay_cpu_cores"), 0);
  EXPECT_GT(Num(j, "experience_steps"), 0);
  EXPECT_EQ(Num(j, "lost_steps"), 0);
  EXPECT_EQ(Num(j, "missing_steps"), 0);
  EXPECT_EQ(Num(j, "duplicate_steps"), 0);
}

}  // namespace
