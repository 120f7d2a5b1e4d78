// Crash faults of a fleet on loopback, as real processes (rpl-replay, rpl-learner, rpl-actor)
// in this test's own DDS domain and temp directory:
//
// - ReplayCrashTest: rpl-replay (with a durability dir) is killed with SIGKILL mid-run and
//   restarted on the same data directory and port; the actors keep driving, resend what was
//   not acknowledged, and finish. Afterwards the replay service holds every transition each
//   vehicle published (per vehicle: accepted == published, 0 missing). The test prints the
//   transitions lost and the time to recover (restart -> first newly accepted chunk) as a
//   "RESULT ..." line, the figures of docs/reliability.md.
// - LearnerCrashTest: rpl-learner is killed with SIGKILL after publishing versions and
//   restarted on the same out_dir and port; it resumes from its checkpoint, its version numbers
//   continue above every number it published before (files on disk unchanged, none reissued
//   with other weights) and the actor's applied versions never go back.
#include <signal.h>

#include <cstdio>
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
#include "tests/local_fleet_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;

// Every line a child printed so far (waiting at most `wait` for the first).
std::vector<std::string> Drain(Child* c, absl::Duration wait) {
  std::vector<std::string> lines;
  for (std::string l = c->ReadLine(wait); !l.empty(); l = c->ReadLine(absl::ZeroDuration())) {
    lines.push_back(l);
  }
  return lines;
}

// Samples of `address`'s /metrics, or empty when it cannot be read.
std::vector<MetricSample> Scrape(const std::string& address) {
  auto body = HttpGet(address, "/metrics");
  if (!body.ok()) return {};
  return ParseMetrics(*body);
}

double Value(const std::vector<MetricSample>& samples, const std::string& name) {
  for (const MetricSample& s : samples) {
    if (s.name == name && s.labels.empty()) return s.value;
  }
  return -1;
}

// Reads the actor's "final <vehicle> steps N experience_steps M episodes E" lines until it
// exits: vehicle -> M.
std::map<std::string, int64_t> FinalSteps(Child* actor, absl::Duration timeout) {
  std::map<std::string, int64_t> out;
  const absl::Time until = absl::Now() + timeout;
  while (absl::Now() < until) {
    const std::string line = actor->ReadLine(until - absl::Now());
    if (line.empty() && !actor->Running()) break;
    std::vector<std::string> w = absl::StrSplit(line, ' ');
    if (w.size() >= 6 && w[0] == "final" && w[4] == "experience_steps") {
      int64_t n = 0;
      if (absl::SimpleAtoi(w[5], &n)) out[w[1]] = n;
    }
  }
  return out;
}

class ReplayCrashTest : public testing_fleet::LocalFleetTest {
 protected:
  // A 100-s route: at 40 x real time an episode takes 2.5 s.
  void SetUp() override { SetUpFleet("replay_crash", 100, 15.0); }

  std::string ReplaySettings() const {
    return absl::StrCat("sequence_length: 16\ndiscount: 0.95\ntable:\n  max_size: 200000\n",
                        "rate_limiter:\n  min_size_to_sample: 32\n",
                        "checkpoint:\n  path: \"\"\n  period_s: 2\n",  // snapshots mid-run
                        "durability:\n  dir: ", (dir_ / "replay-data").string(),
                        "\n  fsync: every_chunk\n");
  }
};

TEST_F(ReplayCrashTest, KillNineOfReplayMidRunLosesNoTransition) {
  StartReplay(ReplaySettings());
  if (HasFatalFailure()) return;
  // (Its stdout is drained below: a full pipe would block it.)
  StartLearner(
      "batch_transitions: 160\nsequence_length: 16\n"
      "publish_every_updates: 200\ncheckpoint_every_updates: 2000\n"
      "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 3\n"
      "mpo:\n  hidden_sizes: [16, 16]\n  num_samples: 4\n  discount: 0.95\n");
  if (HasFatalFailure()) return;
  constexpr int kActors = 2, kVehicles = 2;
  for (int a = 0; a < kActors; ++a) {
    StartActor(absl::StrCat("a", a), kVehicles,
               absl::StrCat("chunk_steps: 25\nnoise: true\neval_every_episodes: 0\n"
                            "max_episodes: 5\nrealtime_factor: 40\nresend_buffer_steps: 20000\n"
                            "resend_stall_s: 2\nfinal_ack_timeout_s: 40\nseed: ",
                            21 + a, "\n"));
    if (HasFatalFailure()) return;
  }

  // Mid-run: once the replay service holds some experience and has written a snapshot.
  const absl::Time warm = absl::Now() + absl::Seconds(30);
  double accepted_before = 0;
  while (absl::Now() < warm) {
    Drain(&learner_, absl::ZeroDuration());
    const auto m = Scrape(replay_metrics_);
    accepted_before = Value(m, "rpl_replay_steps_accepted_total");
    if (accepted_before >= 1500 && Value(m, "rpl_replay_snapshots_total") >= 1) break;
    absl::SleepFor(absl::Milliseconds(50));
  }
  ASSERT_GE(accepted_before, 1500) << Logs("replay");
  const std::string address = replay_address_;
  replay_.Kill();  // SIGKILL: no checkpoint, no orderly goodbye on DDS
  const absl::Time killed = absl::Now();
  absl::SleepFor(absl::Seconds(1));  // the actors drive on into their resend buffers

  // Restart on the same data directory and port (the learner reconnects to it).
  {
    std::ofstream(dir_ / "replay.yaml")
        << "listen_address: " << address << "\nmetrics_address: 127.0.0.1:0\n"
        << "dds:\n  domain_id: " << domain_ << "\nagent: rpl\n"
        << TlsYaml("server") << ReplaySettings();
  }
  const absl::Time restarted = absl::Now();
  ASSERT_TRUE(replay_.Spawn({RPL_REPLAY, "--config", (dir_ / "replay.yaml").string()},
                            Err("replay-restarted")));
  ASSERT_EQ(replay_.WaitForLine("listening on ", absl::Seconds(20)), address)
      << Logs("replay-restarted");
  replay_metrics_ = replay_.WaitForLine("metrics on ", absl::Seconds(5));
  ASSERT_NE(replay_metrics_, "");
  const auto after_start = Scrape(replay_metrics_);
  const double recovered_steps = Value(after_start, "rpl_replay_recovered_steps");
  const double recovery_s = Value(after_start, "rpl_replay_recovery_seconds");
  EXPECT_GE(recovered_steps, 0);
  double first_accept_s = -1;
  const absl::Time give_up = absl::Now() + absl::Seconds(30);
  while (absl::Now() < give_up) {
    Drain(&learner_, absl::ZeroDuration());
    if (Value(Scrape(replay_metrics_), "rpl_replay_chunks_accepted_total") > 0) {
      first_accept_s = absl::ToDoubleSeconds(absl::Now() - restarted);
      break;
    }
    absl::SleepFor(absl::Milliseconds(20));
  }
  EXPECT_GE(first_accept_s, 0) << "no chunk accepted after the restart" << Logs("replay-restarted");

  // The actors finish their episodes, then wait until everything is acknowledged durable.
  std::map<std::string, int64_t> published;
  int64_t resent = 0;
  for (int a = 0; a < kActors; ++a) {
    const absl::Time until = absl::Now() + absl::Seconds(90);
    while (actors_[a]->Running() && absl::Now() < until) {
      Drain(&learner_, absl::Milliseconds(100));
    }
    for (const auto& [v, n] : FinalSteps(actors_[a].get(), absl::Seconds(10))) published[v] = n;
    EXPECT_EQ(actors_[a]->Wait(absl::Seconds(10)), 0) << Logs(absl::StrCat("actor-a", a));
    // "experience resent_steps N dropped_steps D unacked_steps U"
    for (const std::string& l : actors_[a]->lines()) {
      std::vector<std::string> w = absl::StrSplit(l, ' ');
      int64_t n = 0;
      if (w.size() >= 7 && w[0] == "experience" && absl::SimpleAtoi(w[2], &n)) {
        resent += n;
        EXPECT_EQ(w[4], "0") << l;  // dropped
        EXPECT_EQ(w[6], "0") << l;  // unacknowledged at the end
      }
    }
  }
  ASSERT_EQ(published.size(), size_t(kActors * kVehicles));

  // The replay service's per-vehicle accounting.
  std::map<std::string, double> accepted, missing;
  const auto m = Scrape(replay_metrics_);
  for (const MetricSample& s : m) {
    if (!s.labels.count("vehicle")) continue;
    const std::string& v = s.labels.at("vehicle");
    if (s.name == "rpl_replay_vehicle_steps_accepted_total") accepted[v] = s.value;
    if (s.name == "rpl_replay_vehicle_missing_steps_total") missing[v] = s.value;
  }
  int64_t lost = 0, total = 0;
  for (const auto& [v, n] : published) {
    EXPECT_GT(n, 0) << v;
    EXPECT_EQ(accepted[v], double(n)) << v << ": replay holds " << accepted[v] << " of " << n;
    EXPECT_EQ(missing[v], 0) << v;
    lost += std::max<int64_t>(0, n - static_cast<int64_t>(accepted[v]));
    total += n;
  }
  EXPECT_EQ(lost, 0);
  const double duplicates = Value(m, "rpl_replay_duplicate_steps_total");
  std::printf(
      "RESULT fault=replay_kill9 published=%lld lost=%lld resent=%lld duplicates_dropped=%.0f "
      "recovered_steps=%.0f "
      "recovery_s=%.3f time_to_recover_s=%.2f (restart -> first new accepted chunk; "
      "down %.1f s)\n",
      static_cast<long long>(total), static_cast<long long>(lost),
      static_cast<long long>(resent), duplicates, recovered_steps, recovery_s,
      first_accept_s, absl::ToDoubleSeconds(restarted - killed));
  std::fflush(stdout);

  learner_.Signal(SIGINT);
  learner_.ReadToEnd(absl::Seconds(30));
  EXPECT_EQ(learner_.Wait(absl::Seconds(30)), 0) << Logs("learner");
  replay_.Signal(SIGINT);
  EXPECT_EQ(replay_.Wait(absl::Seconds(30)), 0) << Logs("replay-restarted");
}

class LearnerCrashTest : public testing_fleet::LocalFleetTest {
 protected:
  void SetUp() override { SetUpFleet("learner_crash", 100, 15.0); }
};

// version -> SHA-256 of the policy file is what "never reissued with other weights" means on
// disk: the files' bytes of the versions published before the kill never change.
std::map<std::string, std::string> PolicyFiles(const fs::path& dir) {
  std::map<std::string, std::string> out;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->path().extension() != ".rplw") continue;
    out[it->path().filename().string()] = testing_process::ReadFile(it->path().string());
  }
  return out;
}

TEST_F(LearnerCrashTest, KillNineResumesFromTheCheckpointAndNeverReusesAVersion) {
  StartReplay("sequence_length: 16\ndiscount: 0.95\nrate_limiter:\n  min_size_to_sample: 32\n");
  if (HasFatalFailure()) return;
  const std::string learner_settings =
      "batch_transitions: 160\nsequence_length: 16\n"
      "publish_every_updates: 5\ncheckpoint_every_updates: 10\n"
      "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 3\n"
      "mpo:\n  hidden_sizes: [16, 16]\n  num_samples: 4\n  discount: 0.95\n";
  StartLearner(learner_settings);
  if (HasFatalFailure()) return;
  StartActor("a0", 2,
             "chunk_steps: 25\neval_every_episodes: 0\nrealtime_factor: 40\nseed: 5\n");
  if (HasFatalFailure()) return;

  // Until a few versions are out and a checkpoint exists.
  std::set<uint64_t> before;
  auto parse = [](const std::string& line, const std::string& prefix, uint64_t* v) {
    if (line.rfind(prefix, 0) != 0) return false;
    std::vector<std::string> w = absl::StrSplit(line.substr(prefix.size()), ' ');
    return !w.empty() && absl::SimpleAtoi(w[0], v);
  };
  const fs::path ckpt = dir_ / "learner" / "checkpoint" / "learner_state.bin";
  const absl::Time deadline = absl::Now() + absl::Seconds(40);
  while (absl::Now() < deadline && !(before.size() >= 4 && fs::exists(ckpt))) {
    for (const std::string& l : Drain(&learner_, absl::Milliseconds(100))) {
      uint64_t v;
      if (parse(l, "published version ", &v)) before.insert(v);
    }
  }
  ASSERT_GE(before.size(), 4u) << Logs("learner");
  ASSERT_TRUE(fs::exists(ckpt)) << Logs("learner");
  learner_.Kill();  // SIGKILL
  // Every version it ever published is on disk (persisted before it was served).
  const fs::path versions = dir_ / "learner" / "policy_versions";
  const auto files_before = PolicyFiles(versions);
  uint64_t max_on_disk = 0;
  for (const auto& [name, bytes] : files_before) {
    uint64_t v = 0;
    ASSERT_TRUE(absl::SimpleAtoi(name.substr(8, 8), &v)) << name;
    max_on_disk = std::max(max_on_disk, v);
  }
  EXPECT_GE(max_on_disk, *before.rbegin());

  // Restart on the same out_dir and port: the actor reconnects to it.
  const std::string address = policy_address_;
  {
    std::ofstream(dir_ / "learner.yaml")
        << "agent: rpl\nreplay_address: " << replay_address_ << "\n"
        << "listen_address: " << address << "\nmetrics_address: 127.0.0.1:0\n"
        << "out_dir: " << (dir_ / "learner").string() << "\n"
        << "fleet: " << kFleet << "\n"
        << TlsYaml("server", "learner") << learner_settings;
  }
  const absl::Time restarted = absl::Now();
  ASSERT_TRUE(learner_.Spawn({RPL_LEARNER, "--config", (dir_ / "learner.yaml").string()},
                             Err("learner-restarted")));
  ASSERT_EQ(learner_.WaitForLine("listening on ", absl::Seconds(30)), address)
      << Logs("learner-restarted");
  std::set<uint64_t> after;
  double first_version_s = -1;
  const absl::Time until = absl::Now() + absl::Seconds(30);
  while (absl::Now() < until && after.size() < 2) {
    for (const std::string& l : Drain(&learner_, absl::Milliseconds(100))) {
      uint64_t v;
      if (parse(l, "published version ", &v)) after.insert(v);
    }
    if (after.size() == 1 && first_version_s < 0) {
      first_version_s = absl::ToDoubleSeconds(absl::Now() - restarted);
    }
  }
  ASSERT_GE(after.size(), 2u) << Logs("learner-restarted");
  EXPECT_NE(Logs("learner-restarted").find("restored "), std::string::npos)
      << Logs("learner-restarted");
  EXPECT_GT(*after.begin(), max_on_disk) << "a version number was handed out again";
  // The files of the versions published before the kill are unchanged.
  const auto files_after = PolicyFiles(versions);
  for (const auto& [name, bytes] : files_before) {
    ASSERT_TRUE(files_after.count(name)) << name;
    EXPECT_EQ(files_after.at(name), bytes) << name << " was rewritten";
  }

  // The actor reconnects and applies a version of the restarted learner; its applied versions
  // never go back.
  bool applied_new = false;
  const absl::Time reconnect = absl::Now() + absl::Seconds(30);
  while (!applied_new && absl::Now() < reconnect) {
    Drain(&learner_, absl::ZeroDuration());
    for (const std::string& l : Drain(actors_[0].get(), absl::Milliseconds(100))) {
      uint64_t v;
      if (parse(l, "applied policy version ", &v) && v > max_on_disk) applied_new = true;
    }
  }
  EXPECT_TRUE(applied_new) << Logs("actor-a0");
  learner_.Signal(SIGINT);
  learner_.ReadToEnd(absl::Seconds(30));
  EXPECT_EQ(learner_.Wait(absl::Seconds(30)), 0) << Logs("learner-restarted");
  actors_[0]->Signal(SIGINT);
  actors_[0]->ReadToEnd(absl::Seconds(30));
  EXPECT_EQ(actors_[0]->Wait(absl::Seconds(10)), 0) << Logs("actor-a0");
  uint64_t last = 0;
  int applied = 0;
  for (const std::string& l : actors_[0]->lines()) {
    uint64_t v;
    if (!parse(l, "applied policy version ", &v)) continue;
    EXPECT_GT(v, last) << "the actor went from version " << last << " to " << v;
    last = std::max(last, v);
    ++applied;
  }
  EXPECT_GE(applied, 3);
  std::printf("RESULT fault=learner_kill9 versions_before=%llu..%llu versions_after=%llu..%llu "
              "actor_last_applied=%llu time_to_first_version_s=%.2f (restart -> first version "
              "published)\n",
              static_cast<unsigned long long>(*before.begin()),
              static_cast<unsigned long long>(*before.rbegin()),
              static_cast<unsigned long long>(*after.begin()),
              static_cast<unsigned long long>(*after.rbegin()),
              static_cast<unsigned long long>(last), first_version_s);
  replay_.Signal(SIGINT);
  EXPECT_EQ(replay_.Wait(absl::Seconds(30)), 0) << Logs("replay");
}

}  // namespace
}  // namespace rpl
