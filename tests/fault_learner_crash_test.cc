// Fault injection: rpl-learner killed with SIGKILL in the middle of a run of the distributed
// system (rpl-replay, rpl-learner, two rpl-actor processes of two vehicles; real processes,
// real Cyclone DDS in this test's own domain, real gRPC on 127.0.0.1) and restarted on the same
// out_dir (checkpoint, policy_versions/) and the same port.
//
// Checks what the fleet promises for a learner crash:
// - the policy versions the vehicles see stay strictly monotonic: a PolicyClient watching the
//   learner through the crash, and each actor's "applied policy version N" lines, never see a
//   lower number, and no number comes back with other weights (every version fetched again
//   from the restarted learner has the SHA-256 it had before the crash);
// - the vehicles keep driving while the learner is down (every actor's step counters keep
//   increasing, no actor exits, none applies anything);
// - after the restart the versions advance again and every actor applies them.
// Measured (printed as "fault-result ..." and recorded as test properties): time from the
// restart to the first new version an actor applied, and to every actor having applied one
// (at most kMaxRecovery).
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "actor/policy_client.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/local_fleet_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;

constexpr int kActors = 2;
constexpr int kVehiclesPerActor = 2;
// Versions published before the crash (the one at start included).
constexpr int kVersionsBeforeCrash = 3;
// How long the learner stays down.
constexpr absl::Duration kDown = absl::Seconds(6);
// Restart -> every actor applied a new version, at most. Measured: 1.8 s since the actors' watch
// waits for the channel (wait-for-ready, reconnect backoff 100 ms to 2 s); 10.3 s before, when
// the first retry after the restart failed fast on the channel still in TRANSIENT_FAILURE.
constexpr absl::Duration kMaxRecovery = absl::Seconds(15);

constexpr char kLearnerSettings[] =
    "batch_transitions: 240\nsequence_length: 16\n"
    "publish_every_updates: 5\ncheckpoint_every_updates: 5\n"
    "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 3\n"
    "mpo:\n  hidden_sizes: [32, 32]\n  num_samples: 8\n  discount: 0.95\n";

// `line` starts with `prefix` followed by a number: that number.
bool ParseNumberAfter(const std::string& line, const std::string& prefix, uint64_t* v) {
  if (line.rfind(prefix, 0) != 0) return false;
  std::vector<std::string> words = absl::StrSplit(line.substr(prefix.size()), ' ');
  return !words.empty() && absl::SimpleAtoi(words[0], v);
}

// A vehicle's-eye view of the policy API through the crash: watches the learner, reconnecting
// when the stream ends, and records every version it is sent with its weights' SHA-256.
class VersionWatcher {
 public:
  struct Seen {
    uint64_t version;
    std::string sha256;
    absl::Time at;
  };
  VersionWatcher(const std::string& address, const TlsConfig& tls) {
    auto client = actor::PolicyClient::Create(
        {.server_address = address, .vehicle_id = "fault-watcher", .tls = tls,
         .watch_wait_for_ready = true});
    if (client.ok()) client_ = *std::move(client);
    thread_ = std::thread([this] { Run(); });
  }
  ~VersionWatcher() { Stop(); }
  void Stop() {
    stop_ = true;
    if (client_) client_->Cancel();
    if (thread_.joinable()) thread_.join();
  }
  std::vector<Seen> seen() {
    std::lock_guard<std::mutex> l(mu_);
    return seen_;
  }
  std::vector<std::string> errors() {
    std::lock_guard<std::mutex> l(mu_);
    return errors_;
  }

 private:
  void Run() {
    if (!client_) return;
    uint64_t after = 0;
    while (!stop_) {
      absl::Status s = client_->Watch(after, [&](absl::StatusOr<actor::FetchedPolicy> p) {
        std::lock_guard<std::mutex> l(mu_);
        if (!p.ok()) {
          errors_.push_back(std::string(p.status().message()));
        } else {
          seen_.push_back({p->version, p->weights_sha256, absl::Now()});
          after = std::max(after, p->version);
        }
        return !stop_.load();
      });
      (void)s;  // the learner is down or restarting: retry
      if (!stop_) absl::SleepFor(absl::Milliseconds(100));
    }
  }

  std::unique_ptr<actor::PolicyClient> client_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::mutex mu_;
  std::vector<Seen> seen_;
  std::vector<std::string> errors_;
};

class FaultLearnerCrashTest : public testing_fleet::LocalFleetTest {
 protected:
  // A 200-s route at 50 x real time: episodes of about 4 s.
  void SetUp() override { SetUpFleet("fault_learner", 200, 16.0); }

  // Every stdout line the learner and the actors printed so far, with the time it was read.
  void Poll(absl::Duration wait) {
    const absl::Time now = absl::Now();
    for (std::string l = learner_.ReadLine(wait); !l.empty();
         l = learner_.ReadLine(absl::ZeroDuration())) {
      uint64_t v;
      if (ParseNumberAfter(l, "published version ", &v)) published_.push_back(v);
    }
    for (int a = 0; a < static_cast<int>(actors_.size()); ++a) {
      for (std::string l = actors_[a]->ReadLine(absl::Milliseconds(10)); !l.empty();
           l = actors_[a]->ReadLine(absl::ZeroDuration())) {
        uint64_t v;
        if (ParseNumberAfter(l, "applied policy version ", &v)) applied_[a].push_back({v, now});
      }
    }
  }
  uint64_t MaxApplied(int a) const {
    return applied_[a].empty() ? 0 : applied_[a].back().first;
  }

  // The sum of the actor's rpl_vehicle_steps_total, or -1 when it cannot be scraped.
  double ActorSteps(int a) {
    auto body = HttpGet(actor_metrics_[a], "/metrics");
    if (!body.ok()) return -1;
    double sum = 0;
    for (const MetricSample& s : ParseMetrics(*body)) {
      if (s.name == "rpl_vehicle_steps_total") sum += s.value;
    }
    return sum;
  }

  std::vector<uint64_t> published_;  // the learner's "published version N" lines, both runs
  std::vector<std::vector<std::pair<uint64_t, absl::Time>>> applied_ =
      std::vector<std::vector<std::pair<uint64_t, absl::Time>>>(kActors);
};

TEST_F(FaultLearnerCrashTest, VersionsStayMonotonicVehiclesKeepDrivingAndRecoverAfterKill9) {
  StartReplay("sequence_length: 16\ndiscount: 0.95\ntable:\n  max_size: 200000\n"
              "rate_limiter:\n  min_size_to_sample: 32\n");
  if (HasFatalFailure()) return;
  StartLearner(kLearnerSettings);
  if (HasFatalFailure()) return;
  const std::string policy_address = policy_address_;
  for (int a = 0; a < kActors; ++a) {
    StartActor(absl::StrCat("a", a), kVehiclesPerActor,
               absl::StrCat("chunk_steps: 25\nnoise: true\neval_every_episodes: 2\n"
                            "realtime_factor: 50\nseed: ", 21 + a, "\n"));
    if (HasFatalFailure()) return;
  }
  VersionWatcher watcher(policy_address, ClientTls("operator"));

  // Before the crash: kVersionsBeforeCrash versions published, a checkpoint written, every
  // actor applied the newest of them.
  const fs::path state = dir_ / "learner" / "checkpoint" / "learner_service_state.txt";
  absl::Time deadline = absl::Now() + absl::Seconds(40);
  auto ready = [&] {
    if (published_.size() < size_t(kVersionsBeforeCrash) || !fs::exists(state)) return false;
    for (int a = 0; a < kActors; ++a) {
      if (MaxApplied(a) < published_.back()) return false;
    }
    return true;
  };
  while (absl::Now() < deadline && !ready()) Poll(absl::Milliseconds(100));
  ASSERT_TRUE(ready()) << published_.size() << " versions published, checkpoint "
                       << fs::exists(state) << ", applied " << MaxApplied(0) << " / "
                       << MaxApplied(1) << "\n"
                       << Logs("learner");

  // Crash. What the learner printed before it died is still in the pipe.
  ASSERT_TRUE(learner_.Signal(SIGKILL));
  EXPECT_EQ(learner_.Wait(absl::Seconds(10)), 128 + SIGKILL);
  learner_.ReadToEnd(absl::Seconds(1));
  for (const std::string& l : learner_.lines()) {
    uint64_t v;
    if (ParseNumberAfter(l, "published version ", &v) &&
        std::find(published_.begin(), published_.end(), v) == published_.end()) {
      published_.push_back(v);
    }
  }
  const uint64_t before_crash = published_.back();
  const size_t published_before = published_.size();
  Poll(absl::Milliseconds(200));

  // Down: the vehicles keep driving on what they have.
  std::vector<double> steps_at_crash(kActors);
  for (int a = 0; a < kActors; ++a) steps_at_crash[a] = ActorSteps(a);
  const absl::Time down_until = absl::Now() + kDown;
  while (absl::Now() < down_until) Poll(absl::Milliseconds(200));
  for (int a = 0; a < kActors; ++a) {
    EXPECT_TRUE(actors_[a]->Running()) << "actor a" << a << " exited while the learner was down\n"
                                       << Logs(absl::StrCat("actor-a", a));
    const double steps = ActorSteps(a);
    EXPECT_GT(steps_at_crash[a], 0) << "actor a" << a;
    // At 50 x real time a vehicle drives 250 steps a second; demand a tenth of that.
    EXPECT_GT(steps - steps_at_crash[a], 25.0 * kVehiclesPerActor * absl::ToDoubleSeconds(kDown))
        << "actor a" << a << " did not keep driving: " << steps_at_crash[a] << " -> " << steps;
    EXPECT_LE(MaxApplied(a), before_crash) << "actor a" << a << " applied a version while the "
                                           << "learner was down";
  }

  // Restart on the same out_dir and port.
  learner_.Kill();
  const absl::Time restart = absl::Now();
  StartLearner(kLearnerSettings, policy_address, "learner-restart");
  if (HasFatalFailure()) return;
  const absl::Time listening = absl::Now();
  EXPECT_EQ(policy_address_, policy_address) << "restarted on another port";

  // Recovery: every actor applies a version published by the new run, and then a later one.
  absl::Time first_applied = absl::InfiniteFuture(), all_applied = absl::InfiniteFuture();
  std::vector<absl::Time> actor_first(kActors, absl::InfiniteFuture());
  auto recovered = [&] {
    if (published_.size() < published_before + 2) return false;
    for (int a = 0; a < kActors; ++a) {
      if (MaxApplied(a) < published_[published_before + 1]) return false;
    }
    return true;
  };
  deadline = absl::Now() + absl::Seconds(30);
  while (absl::Now() < deadline && !recovered()) {
    Poll(absl::Milliseconds(100));
    for (int a = 0; a < kActors; ++a) {
      for (const auto& [v, at] : applied_[a]) {
        if (v > before_crash && at < actor_first[a]) actor_first[a] = at;
      }
    }
  }
  for (int a = 0; a < kActors; ++a) {
    first_applied = std::min(first_applied, actor_first[a]);
    all_applied = all_applied == absl::InfiniteFuture() ? actor_first[a]
                                                        : std::max(all_applied, actor_first[a]);
  }
  ASSERT_GE(published_.size(), published_before + 2)
      << "the restarted learner did not publish two versions\n"
      << Logs("learner-restart");
  EXPECT_TRUE(recovered()) << "applied after the restart: " << MaxApplied(0) << " / "
                           << MaxApplied(1) << ", published up to " << published_.back();

  // Monotonic numbers: the learner's, across both runs; each actor's; the watcher's.
  for (size_t i = 1; i < published_.size(); ++i) {
    EXPECT_GT(published_[i], published_[i - 1])
        << "the learner published version " << published_[i] << " after " << published_[i - 1]
        << (i == published_before ? " (the first after the restart)" : "");
  }
  for (int a = 0; a < kActors; ++a) {
    for (size_t i = 1; i < applied_[a].size(); ++i) {
      EXPECT_GT(applied_[a][i].first, applied_[a][i - 1].first)
          << "actor a" << a << " applied version " << applied_[a][i].first << " after "
          << applied_[a][i - 1].first;
    }
  }
  // The watching client reconnects as the actors do; give it the time the actors had.
  for (const absl::Time until = absl::Now() + kMaxRecovery; absl::Now() < until;) {
    const std::vector<VersionWatcher::Seen> so_far = watcher.seen();
    if (!so_far.empty() && so_far.back().version > before_crash) break;
    absl::SleepFor(absl::Milliseconds(100));
  }
  watcher.Stop();
  const std::vector<VersionWatcher::Seen> seen = watcher.seen();
  EXPECT_TRUE(watcher.errors().empty()) << watcher.errors().front();
  std::map<uint64_t, std::string> sha_of;
  bool saw_before = false, saw_after = false;
  for (size_t i = 0; i < seen.size(); ++i) {
    if (i > 0) {
      EXPECT_GT(seen[i].version, seen[i - 1].version)
          << "the watching client was sent version " << seen[i].version << " after "
          << seen[i - 1].version;
    }
    auto [it, fresh] = sha_of.emplace(seen[i].version, seen[i].sha256);
    EXPECT_EQ(it->second, seen[i].sha256) << "version " << seen[i].version << " came twice "
                                          << "with other weights";
    saw_before = saw_before || seen[i].version <= before_crash;
    saw_after = saw_after || seen[i].version > before_crash;
  }
  EXPECT_TRUE(saw_before && saw_after) << "the watcher saw " << seen.size() << " versions";
  // Every number served before the crash still names the same weights.
  auto client = actor::PolicyClient::Create(
      {.server_address = policy_address, .vehicle_id = "fault-checker",
       .tls = ClientTls("operator")});
  ASSERT_TRUE(client.ok()) << client.status();
  for (const auto& [version, sha] : sha_of) {
    auto again = (*client)->Fetch(version);
    ASSERT_TRUE(again.ok()) << "version " << version << ": " << again.status();
    EXPECT_EQ(again->weights_sha256, sha) << "version " << version << " now names other weights";
  }

  // The figures.
  const double to_listening = absl::ToDoubleSeconds(listening - restart);
  const double to_first = absl::ToDoubleSeconds(first_applied - restart);
  const double to_all = absl::ToDoubleSeconds(all_applied - restart);
  std::printf("fault-result learner_kill9 down_s %.1f versions_before %llu first_after %llu "
              "restart_to_listening_s %.2f restart_to_first_applied_s %.2f "
              "restart_to_all_actors_applied_s %.2f\n",
              absl::ToDoubleSeconds(kDown), static_cast<unsigned long long>(before_crash),
              static_cast<unsigned long long>(published_[published_before]), to_listening,
              to_first, to_all);
  EXPECT_LT(to_all, absl::ToDoubleSeconds(kMaxRecovery))
      << "the actors took " << to_all << " s after the restart to apply a new version";
  RecordProperty("restart_to_first_applied_ms", static_cast<int>(to_first * 1000));
  RecordProperty("restart_to_all_actors_applied_ms", static_cast<int>(to_all * 1000));

  // Everything stops cleanly.
  for (int a = 0; a < kActors; ++a) {
    EXPECT_TRUE(actors_[a]->Running()) << "actor a" << a;
    actors_[a]->Signal(SIGINT);
    actors_[a]->ReadToEnd(absl::Seconds(20));
    EXPECT_EQ(actors_[a]->Wait(absl::Seconds(20)), 0) << Logs(absl::StrCat("actor-a", a));
  }
  learner_.Signal(SIGINT);
  EXPECT_EQ(learner_.Wait(absl::Seconds(30)), 0) << Logs("learner-restart");
  replay_.Signal(SIGINT);
  EXPECT_EQ(replay_.Wait(absl::Seconds(30)), 0) << Logs("replay");
}

}  // namespace
}  // namespace rpl
