// Helpers shared by the tests that run rpl-actor as a process against an in-test policy
// service and replay ingest (actor_process_test, policy_signing_test, actor_state_test): the
// replay side that takes the actor's experience over DDS, and reading the actor's /metrics.
#ifndef RPL_TESTS_ACTOR_PROCESS_UTIL_H_
#define RPL_TESTS_ACTOR_PROCESS_UTIL_H_

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"

namespace rpl::testing_actor {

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
