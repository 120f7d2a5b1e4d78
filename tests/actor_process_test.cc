// rpl-actor as a real process in a small distributed system: an in-test PolicyServer over a
// PolicyStore (real gRPC on 127.0.0.1:0), an in-test replay::ExperienceIngest + replay::Table
// on the same DDS domain (real Cyclone DDS on loopback, a per-test domain id), and the actor's
// Prometheus endpoint scraped over HTTP.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "dds/dds.h"
#include "experience.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"
#include "telemetry_topic.h"
#include "tests/actor_process_util.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr int kVehicles = 4;
constexpr int kLength = 8;

using testing_actor::ReadFile;
using testing_actor::SmallPolicy;
using testing_process::Child;

class ActorProcessTest : public testing_dds::DdsFilesTest {
 protected:
  void SetUp() override {
    SetUpDdsFiles("actor_process");

    auto replay = testing_actor::StartTestReplay(domain_id_, topic_,
                                                 testing_actor::kRplObservationSize, kLength);
    ASSERT_TRUE(replay.ok()) << replay.status();
    table_ = std::move(replay->table);
    ingest_ = std::move(replay->ingest);
  }
  void TearDown() override {
    if (ingest_) ingest_->Stop();
    fs::remove_all(dir_);
  }

  // A short route: 2 s standing, 10 s accelerating to 10 m/s, `cruise_s` at 10 m/s, 10 s
  // braking, 2 s standing.
  std::string WriteRoute(int cruise_s) {
    const fs::path p = dir_ / "short_route.csv";
    testing_actor::WriteShortRoute(p, cruise_s, 2);
    return p.string();
  }

  std::string WriteConfig(const std::string& policy_address, const std::string& route,
                          const std::string& extra) {
    const fs::path p = dir_ / "actor.yaml";
    std::ofstream(p) << "actor_id: t0\nvehicles: " << kVehicles << "\nagent: rpl\n"
                     << "policy_address: '" << policy_address << "'\n"
                     << "metrics_address: 127.0.0.1:0\n"
                     << "dds:\n  domain_id: " << domain_id_ << "\n  topic: " << topic_
                     << "\n  telemetry_topic: " << topic_ << "_telemetry\n"
                     << "chunk_steps: 10\nroutes: ['" << route << "']\nnoise: true\n"
                     << "seed: 3\nsim:\n  fleet:\n    mass_kg: [8000, 12000]\n"
                     << extra;
    return p.string();
  }

  // Starts rpl-actor; returns the metrics address it printed.
  std::string Start(Child* child, const std::string& config) {
    child->Spawn({RPL_ACTOR, "--config", config}, (dir_ / "stderr.txt").string());
    const std::string line = child->WaitForPrefix("metrics on ", absl::Seconds(10));
    EXPECT_FALSE(line.empty()) << "stderr: " << ReadFile(dir_ / "stderr.txt");
    return line.size() > 11 ? line.substr(11) : "";
  }

  std::vector<MetricSample> Scrape(const std::string& address) {
    auto body = HttpGet(address, "/metrics");
    EXPECT_TRUE(body.ok()) << body.status();
    return body.ok() ? ParseMetrics(*body) : std::vector<MetricSample>{};
  }

  // The "final VEHICLE steps S experience_steps E episodes N" lines: vehicle -> E.
  static std::map<std::string, int64_t> FinalExperienceSteps(const Child& child) {
    std::map<std::string, int64_t> out;
    for (const std::string& line : child.lines()) {
      std::vector<std::string> f = absl::StrSplit(line, ' ');
      if (f.size() == 8 && f[0] == "final" && f[4] == "experience_steps") {
        int64_t e = 0;
        EXPECT_TRUE(absl::SimpleAtoi(f[5], &e)) << line;
        out[f[1]] = e;
      }
    }
    return out;
  }

  // Waits until the ingest has accepted `steps` steps (true) or the timeout passes.
  bool WaitForAcceptedSteps(int64_t steps, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (ingest_->counters().steps_accepted < steps && absl::Now() < deadline) {
      absl::SleepFor(absl::Milliseconds(20));
    }
    return ingest_->counters().steps_accepted >= steps;
  }

  std::unique_ptr<replay::Table> table_;
  std::unique_ptr<replay::ExperienceIngest> ingest_;
};

TEST_F(ActorProcessTest, DrivesTheSourceAppliesEveryVersionRejectsBadOnesAndAccountsEveryStep) {
  auto store = learner::PolicyStore::Open({});
  ASSERT_TRUE(store.ok()) << store.status();
  auto server = learner::PolicyServer::Start(store->get(), {.listen_address = "127.0.0.1:0"});
  ASSERT_TRUE(server.ok()) << server.status();

  // 50 x real time: 250 steps per second per vehicle; a route of about 1 s of wall time.
  const std::string config = WriteConfig((*server)->address(), WriteRoute(30),
                                         "eval_every_episodes: 3\nrealtime_factor: 50\n");
  Child child;
  const std::string metrics = Start(&child, config);
  ASSERT_FALSE(metrics.empty());

  // No policy yet: the vehicles drive the source and experience arrives.
  ASSERT_TRUE(WaitForAcceptedSteps(200, absl::Seconds(10)))
      << "accepted " << ingest_->counters().steps_accepted << "; stderr "
      << ReadFile(dir_ / "stderr.txt");
  auto samples = Scrape(metrics);
  for (int i = 0; i < kVehicles; ++i) {
    const std::string v = "t0-v" + std::to_string(i);
    EXPECT_EQ(FindMetric(samples, "rpl_vehicle_policy_version", {{"vehicle", v}}), 0.0) << v;
    EXPECT_GT(
        FindMetric(samples, "rpl_vehicle_experience_steps_total", {{"vehicle", v}}).value_or(0),
        0.0)
        << v;
  }

  // Versions 1, 2, 3, each applied in turn.
  for (uint64_t version = 1; version <= 3; ++version) {
    auto published = (*store)->Publish(SmallPolicy(version));
    ASSERT_TRUE(published.ok()) << published.status();
    ASSERT_EQ((*published)->version, version);
    ASSERT_TRUE(
        child.WaitForExactLine("applied policy version " + std::to_string(version), absl::Seconds(10)))
        << "stderr: " << ReadFile(dir_ / "stderr.txt");
  }
  samples = Scrape(metrics);
  for (int i = 0; i < kVehicles; ++i) {
    const std::string v = "t0-v" + std::to_string(i);
    EXPECT_EQ(FindMetric(samples, "rpl_vehicle_policy_version", {{"vehicle", v}}), 3.0) << v;
  }
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_versions_applied_total"), 3.0);
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_version"), 3.0);
  for (const char* reason :
       {"agent_kind", "observation", "bad_signature", "unsigned", "older_version"}) {
    EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", reason}}), 0.0)
        << reason;
  }

  // A version of the other agent kind is rejected; the vehicles keep version 3 and drive on.
  ASSERT_TRUE((*store)->Publish(SmallPolicy(9, policy::AgentKind::kRl)).ok());
  const double steps_before =
      FindMetric(samples, "rpl_vehicle_steps_total", {{"vehicle", "t0-v0"}}).value_or(-1);
  const absl::Time deadline = absl::Now() + absl::Seconds(10);
  do {
    absl::SleepFor(absl::Milliseconds(50));
    samples = Scrape(metrics);
  } while (FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", "agent_kind"}})
                   .value_or(0) < 1 &&
           absl::Now() < deadline);
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", "agent_kind"}}), 1.0);
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_version"), 3.0);
  absl::SleepFor(absl::Milliseconds(300));
  samples = Scrape(metrics);
  EXPECT_GT(FindMetric(samples, "rpl_vehicle_steps_total", {{"vehicle", "t0-v0"}}).value_or(0),
            steps_before);
  EXPECT_EQ(FindMetric(samples, "rpl_vehicle_policy_version", {{"vehicle", "t0-v3"}}), 3.0);
  EXPECT_THAT(ReadFile(dir_ / "stderr.txt"), HasSubstr("a rl policy, this actor runs rpl"));

  // So is one reading the paper's state (version 5; this actor's sim.observation is the
  // default, eco_assist).
  ASSERT_TRUE(
      (*store)
          ->Publish(SmallPolicy(10, policy::AgentKind::kRpl, policy::ObservationMode::kPaper))
          .ok());
  for (const absl::Time until = absl::Now() + absl::Seconds(10);
       FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", "observation"}})
               .value_or(0) < 1 &&
       absl::Now() < until;) {
    absl::SleepFor(absl::Milliseconds(50));
    samples = Scrape(metrics);
  }
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_rejects_total", {{"reason", "observation"}}),
            1.0);
  EXPECT_EQ(FindMetric(samples, "rpl_actor_policy_version"), 3.0);
  EXPECT_THAT(ReadFile(dir_ / "stderr.txt"),
              HasSubstr("policy version 5: the policy reads the paper state (6 inputs), the sim "
                        "config's observation is eco_assist (9 inputs)"));

  // The learner goes away and comes back on the same port: the actor keeps driving and picks
  // up the next version.
  const int port = (*server)->port();
  (*server)->Shutdown();
  (*server).reset();
  absl::SleepFor(absl::Milliseconds(500));
  server = learner::PolicyServer::Start(store->get(),
                                        {.listen_address = "127.0.0.1:" + std::to_string(port)});
  ASSERT_TRUE(server.ok()) << server.status();
  ASSERT_TRUE((*store)->Publish(SmallPolicy(5)).ok());  // version 6
  ASSERT_TRUE(child.WaitForExactLine("applied policy version 6", absl::Seconds(15)))
      << "stderr: " << ReadFile(dir_ / "stderr.txt");

  // An evaluation drive (every 3rd episode) has been reported before the stop.
  for (const absl::Time until = absl::Now() + absl::Seconds(15); absl::Now() < until;) {
    child.ReadAvailable();
    bool seen = false;
    for (const std::string& line : child.lines()) seen |= line.find(" eval mpg ") != std::string::npos;
    if (seen) break;
    absl::SleepFor(absl::Milliseconds(100));
  }

  // SIGTERM: a clean stop, experience flushed.
  ASSERT_TRUE(child.Signal(SIGTERM));
  child.ReadToEnd(absl::Seconds(15));
  EXPECT_EQ(child.Wait(absl::Seconds(10)), 0) << ReadFile(dir_ / "stderr.txt");
  const std::map<std::string, int64_t> published = FinalExperienceSteps(child);
  ASSERT_EQ(published.size(), static_cast<size_t>(kVehicles));
  int64_t total = 0;
  for (const auto& [v, steps] : published) {
    EXPECT_GT(steps, 0) << v;
    total += steps;
  }
  // Every step the actor published arrived once, in order.
  EXPECT_TRUE(WaitForAcceptedSteps(total, absl::Seconds(10)));
  const replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, total);
  EXPECT_EQ(c.vehicles, kVehicles);
  EXPECT_EQ(c.gaps, 0);
  EXPECT_EQ(c.missing_steps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
  EXPECT_EQ(c.chunks_rejected, 0);
  EXPECT_GT(c.sequences_inserted, 0);
  // Training and evaluation episodes were reported.
  bool train = false, eval = false;
  for (const std::string& line : child.lines()) {
    train |= line.find(" train mpg ") != std::string::npos;
    eval |= line.find(" eval mpg ") != std::string::npos;
  }
  EXPECT_TRUE(train);
  EXPECT_TRUE(eval);
  (*server)->Shutdown();
}

TEST_F(ActorProcessTest, StopsAfterMaxEpisodesWithEvalDrivesAndTelemetry) {
  // A telemetry reader that joins before the actor.
  const std::string telemetry_topic = topic_ + "_telemetry";
  dds_entity_t participant = 0, topic = 0;
  dds_qos_t* qos = nullptr;
  ASSERT_TRUE(
      dds::OpenTelemetryTopic(domain_id_, telemetry_topic, &participant, &topic, &qos).ok());
  const dds_entity_t reader = dds_create_reader(participant, topic, qos, nullptr);
  dds_delete_qos(qos);
  ASSERT_GT(reader, 0);

  // Episodes 0 (train), 1 (eval), 2 (train); 10 x real time, about 3.5 s an episode.
  const std::string config = WriteConfig(
      "", WriteRoute(10), "eval_every_episodes: 2\nmax_episodes: 3\nrealtime_factor: 10\n");
  Child child;
  const std::string metrics = Start(&child, config);
  ASSERT_FALSE(metrics.empty());
  const std::string eval_line = child.WaitForPrefix("episode t0-v0 1 eval", absl::Seconds(20));
  ASSERT_FALSE(eval_line.empty()) << ReadFile(dir_ / "stderr.txt");
  EXPECT_THAT(eval_line, HasSubstr("policy_version 0"));
  auto samples = Scrape(metrics);
  EXPECT_EQ(
      FindMetric(samples, "rpl_vehicle_episodes_total", {{"vehicle", "t0-v0"}, {"kind", "eval"}}),
      1.0);
  EXPECT_EQ(
      FindMetric(samples, "rpl_vehicle_episodes_total", {{"vehicle", "t0-v0"}, {"kind", "train"}}),
      1.0);
  EXPECT_GT(FindMetric(samples, "rpl_vehicle_cycle_mpg", {{"vehicle", "t0-v0"}, {"kind", "eval"}})
                .value_or(0),
            0.0);
  EXPECT_GT(FindMetric(samples, "rpl_vehicle_running_mpg", {{"vehicle", "t0-v0"}}).value_or(0),
            0.0);

  // It stops by itself.
  child.ReadToEnd(absl::Seconds(30));
  EXPECT_EQ(child.Wait(absl::Seconds(10)), 0) << ReadFile(dir_ / "stderr.txt");
  const std::map<std::string, int64_t> published = FinalExperienceSteps(child);
  ASSERT_EQ(published.size(), static_cast<size_t>(kVehicles));
  int64_t total = 0;
  for (const auto& [v, steps] : published) total += steps;
  EXPECT_TRUE(WaitForAcceptedSteps(total, absl::Seconds(10)));
  EXPECT_EQ(ingest_->counters().steps_accepted, total);
  EXPECT_EQ(ingest_->counters().gaps, 0);
  EXPECT_EQ(ingest_->counters().duplicate_steps, 0);
  int episodes = 0;
  for (const std::string& line : child.lines()) episodes += line.rfind("episode ", 0) == 0;
  EXPECT_EQ(episodes, 3 * kVehicles);
  // Only the two training episodes wrote experience: the steps of each, plus its final state.
  for (const std::string& line : child.lines()) {
    if (line.rfind("final ", 0) == 0) {
      EXPECT_THAT(line, HasSubstr(" episodes 3")) << line;
    }
  }

  // One telemetry sample per vehicle per episode (KEEP_LAST 1 per vehicle: the last one).
  std::map<std::string, rpl_VehicleTelemetry> last;
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (last.size() < kVehicles && absl::Now() < deadline) {
    void* ptrs[16] = {nullptr};
    dds_sample_info_t infos[16];
    const int n = dds_take(reader, ptrs, infos, 16, 16);
    for (int k = 0; k < n; ++k) {
      if (infos[k].valid_data) {
        const auto* t = static_cast<const rpl_VehicleTelemetry*>(ptrs[k]);
        last[t->vehicle_id] = *t;
      }
    }
    if (n > 0) dds_return_loan(reader, ptrs, n);
    absl::SleepFor(absl::Milliseconds(20));
  }
  dds_delete(participant);
  ASSERT_EQ(last.size(), static_cast<size_t>(kVehicles));
  for (const auto& [v, t] : last) {
    EXPECT_GT(t.running_mpg, 0.0) << v;
    EXPECT_GT(t.last_cycle_mpg, 0.0) << v;
    EXPECT_GT(t.time_s, 0.0) << v;
    EXPECT_EQ(t.policy_version, 0u) << v;
  }
}

}  // namespace
}  // namespace rpl
