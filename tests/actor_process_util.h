// Helpers shared by the tests that run rpl-actor as a process against an in-test policy
// service and replay ingest (actor_process_test, policy_signing_test, actor_state_test): the
// policies and the route they drive, the replay side that takes the actor's experience over
// DDS, and reading the actor's /metrics and files.
#ifndef RPL_TESTS_ACTOR_PROCESS_UTIL_H_
#define RPL_TESTS_ACTOR_PROCESS_UTIL_H_

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "policy/agent_policy.h"
#include "policy/mlp.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"

namespace rpl::testing_actor {

// The whole file, "" when it cannot be read.
inline std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A policy with hidden layers [16, 16] (residual by default, or an RL one), residual active,
// reading the eco_assist state (the default sim config's) unless told otherwise.
inline policy::AgentPolicy SmallPolicy(
    uint64_t seed, policy::AgentKind kind = policy::AgentKind::kRpl,
    policy::ObservationMode mode = policy::ObservationMode::kEcoAssist) {
  policy::AgentPolicy p;
  p.kind = kind;
  p.actor = *policy::Mlp::Create({policy::ObservationSize(kind, mode), 16, 16, policy::kHeadSize},
                                 {.seed = seed});
  p.residual_active = true;
  return p;
}

// A short route at `path`: 2 s standing, 10 s accelerating to 10 m/s, `cruise_s` at 10 m/s,
// 10 s braking to a stop, `end_standing_s` standing.
inline void WriteShortRoute(const std::filesystem::path& path, int cruise_s, int end_standing_s) {
  std::ofstream out(path);
  out << "time_s,speed_mps\n";
  int t = 0;
  auto add = [&](int v) { out << t++ << "," << v << "\n"; };
  for (int i = 0; i < 2; ++i) add(0);
  for (int i = 1; i <= 10; ++i) add(i);
  for (int i = 0; i < cruise_s; ++i) add(10);
  for (int i = 9; i >= 0; --i) add(i);
  for (int i = 0; i < end_standing_s; ++i) add(0);
}

// The floats of an RPL actor's observation on the default sim config (eco_assist).
inline constexpr int kRplObservationSize =
    policy::ObservationSize(policy::AgentKind::kRpl, policy::ObservationMode::kEcoAssist);

// A replay table (room for 100,000 sequences of `sequence_length` steps of obs_size + 5
// floats) and a DDS ingest into it on (domain_id, topic).
struct TestReplay {
  std::unique_ptr<replay::Table> table;
  std::unique_ptr<replay::ExperienceIngest> ingest;
};
inline absl::StatusOr<TestReplay> StartTestReplay(int domain_id, const std::string& topic,
                                                  int obs_size, int sequence_length) {
  replay::TableOptions topt;
  topt.max_size = 100000;
  topt.spec = {sequence_length, obs_size + 5};
  TestReplay out;
  auto table = replay::Table::Create(topt);
  if (!table.ok()) return table.status();
  out.table = *std::move(table);
  replay::IngestOptions io;
  io.domain_id = domain_id;
  io.topic = topic;
  io.obs_size = obs_size;
  io.sequence_length = sequence_length;
  auto ingest = replay::ExperienceIngest::Create(io, out.table.get());
  if (!ingest.ok()) return ingest.status();
  out.ingest = *std::move(ingest);
  return out;
}

// A fixture's view of the actor's /metrics; metrics_ is the address the actor printed.
class ActorMetricsReader {
 protected:
  std::vector<MetricSample> Scrape() {
    auto body = HttpGet(metrics_, "/metrics");
    EXPECT_TRUE(body.ok()) << body.status();
    return body.ok() ? ParseMetrics(*body) : std::vector<MetricSample>{};
  }
  // The sample's value, -1 when the actor does not export it.
  double Metric(const std::string& name, const std::map<std::string, std::string>& labels = {}) {
    return FindMetric(Scrape(), name, labels).value_or(-1);
  }
  double Rejects(const std::string& reason) {
    return Metric("rpl_actor_policy_rejects_total", {{"reason", reason}});
  }
  // Waits (10 s at most) until the reason's reject count reaches `n`.
  bool WaitForRejects(const std::string& reason, double n) {
    const absl::Time deadline = absl::Now() + absl::Seconds(10);
    while (Rejects(reason) < n && absl::Now() < deadline) absl::SleepFor(absl::Milliseconds(50));
    return Rejects(reason) >= n;
  }

  std::string metrics_;
};

}  // namespace rpl::testing_actor

#endif  // RPL_TESTS_ACTOR_PROCESS_UTIL_H_
