// The distributed system end to end, as separate processes on loopback: rpl-replay, rpl-learner
// and two rpl-actor processes of four vehicles each, over real Cyclone DDS (this test's own
// domain) and real gRPC, scraped by a real Prometheus server.
//
// Checks what the fleet promises: the policy version advances at least three times and every
// actor applies each version; the replay service holds every step each vehicle published (per
// vehicle: none missing, none twice); Prometheus returns per-vehicle MPG series for all eight
// vehicles; every process stops cleanly (exit 0) on SIGINT.
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"
#include "tests/prometheus_util.h"
#include "tests/local_fleet_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;
using testing_prometheus::PrometheusServer;

constexpr int kActors = 2;
constexpr int kVehiclesPerActor = 4;
constexpr int kMinVersions = 4;  // version 1 at start, then at least three advances

class FleetIntegrationTest : public testing_fleet::LocalFleetTest {
 protected:
  // A 200-s route: episodes end every few seconds at 50 x real time.
  void SetUp() override { SetUpFleet("fleet_integration", 200, 16.0); }
};

// Reads every line a child printed so far (without waiting more than `wait`).
std::vector<std::string> Drain(Child* c, absl::Duration wait) {
  std::vector<std::string> lines;
  for (std::string l = c->ReadLine(wait); !l.empty(); l = c->ReadLine(absl::ZeroDuration())) {
    lines.push_back(l);
  }
  return lines;
}

TEST_F(FleetIntegrationTest, VersionsAdvanceEveryActorAppliesThemAndReplayHoldsEveryStep) {
  StartReplay("sequence_length: 16\ndiscount: 0.95\ntable:\n  max_size: 200000\n"
              "rate_limiter:\n  min_size_to_sample: 32\n");
  if (HasFatalFailure()) return;
  // Learner: small networks so that updates are quick on two cores; the residual is applied at
  // once (a huge beta) so that the vehicles really drive on the published weights.
  StartLearner(
      "batch_transitions: 240\nsequence_length: 16\n"
      "publish_every_updates: 10\ncheckpoint_every_updates: 100\n"
      "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 3\n"
      "mpo:\n  hidden_sizes: [32, 32]\n  num_samples: 8\n  discount: 0.95\n");
  if (HasFatalFailure()) return;
  // Two actors of four vehicles.
  for (int a = 0; a < kActors; ++a) {
    StartActor(absl::StrCat("a", a), kVehiclesPerActor,
               absl::StrCat("chunk_steps: 25\nnoise: true\neval_every_episodes: 2\n"
                            "realtime_factor: 50\nseed: ", 11 + a, "\n"));
    if (HasFatalFailure()) return;
  }
  Child& replay = replay_;
  Child& learner = learner_;
  std::vector<std::unique_ptr<Child>>& actors = actors_;
  const std::string& replay_metrics = replay_metrics_;
  auto prometheus = PrometheusServer::Start(
      {{"replay", replay_metrics_}, {"learner", learner_metrics_},
       {"actor-a0", actor_metrics_[0]}, {"actor-a1", actor_metrics_[1]}},
      dir_ / "prometheus");
  ASSERT_NE(prometheus, nullptr);

  // Versions: the learner's "published version N" lines and each actor's "applied policy
  // version N" lines, until at least kMinVersions are published and every actor applied each.
  std::set<uint64_t> published;
  std::vector<std::set<uint64_t>> applied(kActors);
  auto parse_tail = [](const std::string& line, const std::string& prefix, uint64_t* v) {
    if (line.rfind(prefix, 0) != 0) return false;
    std::vector<std::string> words = absl::StrSplit(line.substr(prefix.size()), ' ');
    return !words.empty() && absl::SimpleAtoi(words[0], v);
  };
  const absl::Time deadline = absl::Now() + absl::Seconds(180);
  bool all_applied = false;
  while (absl::Now() < deadline && !all_applied) {
    for (const std::string& l : Drain(&learner, absl::Milliseconds(100))) {
      uint64_t v;
      if (parse_tail(l, "published version ", &v)) published.insert(v);
    }
    for (int a = 0; a < kActors; ++a) {
      for (const std::string& l : Drain(actors[a].get(), absl::Milliseconds(50))) {
        uint64_t v;
        if (parse_tail(l, "applied policy version ", &v)) applied[a].insert(v);
      }
    }
    if (published.size() >= kMinVersions) {
      all_applied = true;
      for (int a = 0; a < kActors; ++a) {
        for (uint64_t v : published) all_applied = all_applied && applied[a].count(v) > 0;
      }
    }
  }
  ASSERT_GE(published.size(), size_t(kMinVersions)) << Logs("learner");
  const uint64_t first = *published.begin(), last = *published.rbegin();
  EXPECT_EQ(last - first + 1, published.size()) << "versions are consecutive";
  for (int a = 0; a < kActors; ++a) {
    for (uint64_t v : published) {
      EXPECT_TRUE(applied[a].count(v)) << "actor a" << a << " never applied version " << v;
    }
  }

  // Per-vehicle MPG through Prometheus, for all eight vehicles.
  nlohmann::json mpg = prometheus->WaitForSeries(
      "count by (vehicle) (rpl_vehicle_cycle_mpg > 0)", kActors * kVehiclesPerActor,
      absl::Seconds(60));
  EXPECT_EQ(mpg.size(), size_t(kActors * kVehiclesPerActor)) << mpg.dump();
  nlohmann::json values = prometheus->WaitForSeries("rpl_vehicle_running_mpg > 0",
                                                    kActors * kVehiclesPerActor, absl::Seconds(30));
  for (const auto& s : values) {
    const double v = PrometheusServer::Value(s);
    EXPECT_GT(v, 3.0) << s.dump();
    EXPECT_LT(v, 20.0) << s.dump();
  }
  // The learner's series, once Prometheus has scraped it after the versions above.
  nlohmann::json updates = prometheus->WaitForSeries(
      absl::StrCat("rpl_learner_updates_total >= ", 10 * (kMinVersions - 1)), 1,
      absl::Seconds(30));
  EXPECT_EQ(updates.size(), 1u) << updates.dump();

  // Stop the actors: they flush their experience and say how many steps each vehicle published.
  std::map<std::string, int64_t> published_steps;
  for (int a = 0; a < kActors; ++a) {
    actors[a]->Signal(SIGINT);
    const absl::Time until = absl::Now() + absl::Seconds(30);
    std::string line;
    while (absl::Now() < until) {
      line = actors[a]->ReadLine(until - absl::Now());
      if (line.empty()) break;
      std::vector<std::string> w = absl::StrSplit(line, ' ');
      // "final <vehicle> steps N experience_steps M episodes E"
      if (w.size() >= 6 && w[0] == "final" && w[4] == "experience_steps") {
        int64_t n = 0;
        ASSERT_TRUE(absl::SimpleAtoi(w[5], &n)) << line;
        published_steps[w[1]] = n;
      }
    }
    EXPECT_EQ(actors[a]->Wait(absl::Seconds(30)), 0) << Logs(absl::StrCat("actor-a", a));
  }
  ASSERT_EQ(published_steps.size(), size_t(kActors * kVehiclesPerActor));

  // The replay service's accounting, once it has taken everything.
  std::map<std::string, double> accepted, missing, duplicate;
  const absl::Time until = absl::Now() + absl::Seconds(30);
  bool match = false;
  while (absl::Now() < until && !match) {
    auto body = HttpGet(replay_metrics, "/metrics");
    ASSERT_TRUE(body.ok()) << body.status();
    accepted.clear();
    for (const MetricSample& s : ParseMetrics(*body)) {
      if (!s.labels.count("vehicle")) continue;
      const std::string& v = s.labels.at("vehicle");
      if (s.name == "rpl_replay_vehicle_steps_accepted_total") accepted[v] = s.value;
      if (s.name == "rpl_replay_vehicle_missing_steps_total") missing[v] = s.value;
      if (s.name == "rpl_replay_vehicle_duplicate_steps_total") duplicate[v] = s.value;
    }
    match = accepted.size() == published_steps.size();
    for (const auto& [v, n] : published_steps) match = match && accepted[v] == double(n);
    if (!match) absl::SleepFor(absl::Milliseconds(200));
  }
  for (const auto& [v, n] : published_steps) {
    EXPECT_GT(n, 0) << v;
    EXPECT_EQ(accepted[v], double(n)) << v << ": replay accepted " << accepted[v] << " of " << n;
    EXPECT_EQ(missing[v], 0) << v;
    EXPECT_EQ(duplicate[v], 0) << v;
  }

  learner.Signal(SIGINT);
  EXPECT_EQ(learner.Wait(absl::Seconds(60)), 0) << Logs("learner");
  replay.Signal(SIGINT);
  EXPECT_EQ(replay.Wait(absl::Seconds(30)), 0) << Logs("replay");
}

}  // namespace
}  // namespace rpl
