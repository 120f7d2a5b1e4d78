// The actor's non-volatile policy state (ActorConfig::state_dir, actor/policy_state.h), end to
// end: rpl-actor as a real process, killed with SIGKILL and started again on the same state
// dir, fed over real gRPC (127.0.0.1:0) by the learner's real PolicyServer over signing
// PolicyStores (a "restarted learner without its checkpoint" is a fresh store of the same key,
// publishing versions 1, 2, ... again with other weights), and an in-test replay ingest (real
// Cyclone DDS on loopback, this test's own domain and topic) so that the vehicles drive. The
// actor's Prometheus endpoint is scraped over HTTP.
//
// Measured (printed as "actor-state-result ..." and recorded as test properties): the time
// from the restart (spawn) to the first step, which is driven on the kept version.
#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "actor/policy_state.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "dds/dds.h"
#include "experience.h"
#include "experience_topic.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"
#include "tests/actor_process_util.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing_actor::ReadFile;
using testing_actor::SmallPolicy;
using testing_process::Child;

constexpr int kVehicles = 2;
constexpr int kLength = 8;

// A second reader of the experience topic (beside the in-test replay ingest): the
// policy_version of every chunk it takes, by vehicle.
class ChunkVersionReader {
 public:
  bool Open(int domain_id, const std::string& topic) {
    dds_qos_t* qos = nullptr;
    if (!dds::OpenExperienceTopic(domain_id, topic, DDS_SECS(10), &participant_, &topic_, &qos)
             .ok()) {
      return false;
    }
    reader_ = dds_create_reader(participant_, topic_, qos, nullptr);
    dds_delete_qos(qos);
    return reader_ > 0;
  }
  ~ChunkVersionReader() {
    if (participant_ > 0) dds_delete(participant_);
  }
  // Every chunk received since the last call: (vehicle, policy_version).
  std::vector<std::pair<std::string, uint64_t>> Take() {
    std::vector<std::pair<std::string, uint64_t>> out;
    constexpr int kMax = 64;
    void* samples[kMax];
    dds_sample_info_t infos[kMax];
    while (true) {
      samples[0] = nullptr;  // the reader's loan
      const dds_return_t n = dds_take(reader_, samples, infos, kMax, kMax);
      if (n <= 0) break;
      for (int i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        const auto* c = static_cast<const rpl_ExperienceChunk*>(samples[i]);
        out.emplace_back(c->vehicle_id, c->policy_version);
      }
      dds_return_loan(reader_, samples, n);
      if (n < kMax) break;
    }
    return out;
  }

 private:
  dds_entity_t participant_ = 0, topic_ = 0, reader_ = 0;
};

// A learner's policy API: a signing store and the real PolicyServer over it.
struct Learner {
  std::unique_ptr<learner::PolicyStore> store;
  std::unique_ptr<learner::PolicyServer> server;
  void Stop() {
    if (server) server->Shutdown();
    server.reset();
  }
  ~Learner() { Stop(); }
};

class ActorStateTest : public testing_dds::DdsFilesTest, protected testing_actor::ActorMetricsReader {
 protected:
  void SetUp() override {
    SetUpDdsFiles("actor_state");
    auto key = WriteNewKeyPair((dir_ / "keys").string());
    ASSERT_TRUE(key.ok()) << key.status();
    key_ = std::make_shared<const SigningKey>(*std::move(key));

    auto replay = testing_actor::StartTestReplay(domain_id_, topic_,
                                                 testing_actor::kRplObservationSize, kLength);
    ASSERT_TRUE(replay.ok()) << replay.status();
    table_ = std::move(replay->table);
    ingest_ = std::move(replay->ingest);
  }
  void TearDown() override {
    if (child_->Running()) {
      child_->Signal(SIGTERM);
      child_->Wait(absl::Seconds(10));
    }
    learner_.Stop();
    if (ingest_) ingest_->Stop();
    fs::remove_all(dir_);
  }

  // A fresh signing store (as a learner that lost its checkpoint) publishing one version per
  // seed, served on 127.0.0.1:0. Replaces the previous learner.
  void StartLearner(const std::vector<uint64_t>& seeds) {
    learner_.Stop();
    auto store = learner::PolicyStore::Open({.signing_key = key_});
    ASSERT_TRUE(store.ok()) << store.status();
    learner_.store = *std::move(store);
    for (uint64_t seed : seeds) Publish(seed);
    auto server = learner::PolicyServer::Start(learner_.store.get(), {});
    ASSERT_TRUE(server.ok()) << server.status();
    learner_.server = *std::move(server);
  }
  // Publishes the next version of the current learner.
  void Publish(uint64_t seed) {
    auto p = learner_.store->Publish(SmallPolicy(seed));
    ASSERT_TRUE(p.ok()) << p.status();
  }
  // The message the current learner sends for `version`.
  rpl::v1::PolicyVersion Message(uint64_t version) {
    auto p = learner_.store->Get(version);
    EXPECT_TRUE(p.ok()) << p.status();
    rpl::v1::PolicyVersion m;
    if (p.ok()) learner::ToProto(**p, true, &m);
    return m;
  }

  fs::path StateDir() const { return dir_ / "state"; }

  // Starts rpl-actor (2 vehicles, 20 x real time) against the current learner, with
  // `state_dir` when not empty; returns false when it did not print its metrics address.
  bool StartActor(const std::string& state_dir) {
    const fs::path route = dir_ / "route.csv";
    if (!fs::exists(route)) {
      testing_actor::WriteShortRoute(route, 40, 0);
    }
    const fs::path config = dir_ / "actor.yaml";
    std::ofstream(config) << "actor_id: st0\nvehicles: " << kVehicles << "\nagent: rpl\n"
                          << "policy_address: 127.0.0.1:" << learner_.server->port() << "\n"
                          << "policy_public_keys: ['"
                          << (dir_ / "keys" / kPublicKeyFileName).string()
                          << "']\nmetrics_address: 127.0.0.1:0\n"
                          << "dds:\n  domain_id: " << domain_id_ << "\n  topic: " << topic_
                          << "\n  telemetry_topic: " << topic_ << "_telemetry\n"
                          << "chunk_steps: 10\nroutes: ['" << route.string() << "']\n"
                          << "realtime_factor: 20\nseed: 5\n"
                          << (state_dir.empty() ? "" : "state_dir: " + state_dir + "\n");
    child_ = std::make_unique<Child>();  // a fresh pipe: nothing left of an earlier run
    ++starts_;
    stderr_ = dir_ / absl::StrCat("stderr_", starts_, ".txt");
    spawned_ = absl::Now();
    if (!child_->Spawn({RPL_ACTOR, "--config", config.string()}, stderr_.string())) return false;
    const std::string line = child_->WaitForPrefix("metrics on ", absl::Seconds(20));
    EXPECT_FALSE(line.empty()) << Stderr();
    metrics_ = line.size() > 11 ? line.substr(11) : "";
    return !metrics_.empty();
  }

  // Waits for "first step policy_version V after_ms T": V, and the time since the spawn (or
  // -1 when the line did not come).
  int64_t FirstStepVersion(absl::Duration* since_spawn = nullptr) {
    const std::string line = child_->WaitForPrefix("first step policy_version ", absl::Seconds(20));
    if (since_spawn != nullptr) *since_spawn = absl::Now() - spawned_;
    uint64_t v = 0;
    const std::string rest = line.size() > 26 ? line.substr(26) : "";
    if (!absl::SimpleAtoi(rest.substr(0, rest.find(' ')), &v)) return -1;
    const size_t ms = rest.find(" after_ms ");
    if (ms == std::string::npos || !absl::SimpleAtoi(rest.substr(ms + 10), &first_step_after_ms_)) {
      return -1;
    }
    return static_cast<int64_t>(v);
  }

  // Whether the actor printed "applied policy version N", already or within 10 s.
  bool WaitForApplied(uint64_t version) {
    for (const std::string& l : child_->lines()) {
      if (l == "applied policy version " + std::to_string(version)) return true;
    }
    return child_->WaitForExactLine("applied policy version " + std::to_string(version),
                                    absl::Seconds(10));
  }
  // Waits until the state file records `version` intact.
  bool WaitForRecorded(uint64_t version) {
    const absl::Time deadline = absl::Now() + absl::Seconds(10);
    while (absl::Now() < deadline) {
      actor::StoredPolicyState s = actor::LoadPolicyState(StateDir().string());
      if (s.message && s.version == version) return true;
      absl::SleepFor(absl::Milliseconds(20));
    }
    return false;
  }
  // Every vehicle's version gauge equals `version`, and the vehicles keep driving.
  void ExpectDrivingOn(uint64_t version) {
    const double steps = Metric("rpl_vehicle_steps_total", {{"vehicle", "st0-v0"}});
    absl::SleepFor(absl::Milliseconds(300));
    EXPECT_GT(Metric("rpl_vehicle_steps_total", {{"vehicle", "st0-v0"}}), steps);
    EXPECT_EQ(Metric("rpl_actor_policy_version"), static_cast<double>(version));
    for (int i = 0; i < kVehicles; ++i) {
      const std::string v = "st0-v" + std::to_string(i);
      EXPECT_EQ(Metric("rpl_vehicle_policy_version", {{"vehicle", v}}),
                static_cast<double>(version))
          << v;
    }
  }
  void KillActor() {
    ASSERT_TRUE(child_->Signal(SIGKILL));
    child_->Wait(absl::Seconds(10));
  }
  void StopActorCleanly() {
    ASSERT_TRUE(child_->Signal(SIGTERM));
    child_->ReadToEnd(absl::Seconds(15));
    EXPECT_EQ(child_->Wait(absl::Seconds(10)), 0) << Stderr();
  }
  std::string Stderr() { return ReadFile(stderr_); }

  std::shared_ptr<const SigningKey> key_;
  std::unique_ptr<replay::Table> table_;
  std::unique_ptr<replay::ExperienceIngest> ingest_;
  Learner learner_;
  std::unique_ptr<Child> child_ = std::make_unique<Child>();
  int starts_ = 0;
  fs::path stderr_;
  absl::Time spawned_;
  int64_t first_step_after_ms_ = -1;  // the actor's own count: since RunActor began
};

// (a) An actor applies version 3, is killed with SIGKILL and started again on the same state
// dir against a learner that lost its checkpoint (a fresh store of the same key offering
// versions 1 and 2 with other weights): it drives version 3 from its first step, refuses the
// older versions and the other version 3, and applies version 4.
TEST_F(ActorStateTest, KeepsTheAppliedVersionAcrossKill9AndRefusesOlderOnes) {
  StartLearner({1, 2, 3});
  if (HasFatalFailure()) return;
  ASSERT_TRUE(StartActor(StateDir().string()));
  ASSERT_TRUE(WaitForApplied(3)) << Stderr();
  ASSERT_TRUE(WaitForRecorded(3)) << Stderr();
  const std::string recorded_sha = Message(3).weights_sha256();
  // Reads the experience the restarted actor writes (the topic is VOLATILE: it sees what is
  // written once it has matched the new writer).
  ChunkVersionReader chunks;
  ASSERT_TRUE(chunks.Open(domain_id_, topic_));
  KillActor();
  if (HasFatalFailure()) return;
  chunks.Take();  // the first run's

  StartLearner({11, 12});
  if (HasFatalFailure()) return;
  ASSERT_TRUE(StartActor(StateDir().string()));
  absl::Duration to_first_step;
  EXPECT_EQ(FirstStepVersion(&to_first_step), 3) << Stderr();
  const int64_t run_actor_ms = first_step_after_ms_;
  EXPECT_THAT(child_->lines(), ::testing::Contains("restored policy version 3 from " +
                                                   actor::PolicyStatePath(StateDir().string())));
  EXPECT_EQ(Metric("rpl_actor_policy_restored_version"), 3.0);
  ASSERT_TRUE(WaitForRejects("older_version", 1)) << Stderr();
  ExpectDrivingOn(3);
  EXPECT_EQ(Metric("rpl_actor_policy_versions_applied_total"), 0.0);
  // Every chunk of experience the restarted vehicles wrote was driven by version 3.
  const auto restarted = chunks.Take();
  EXPECT_FALSE(restarted.empty());
  for (const auto& [vehicle, v] : restarted) EXPECT_EQ(v, 3u) << vehicle;
  EXPECT_THAT(Stderr(), HasSubstr("rejected policy (reason older_version): policy version 2 is "
                                  "older than version 3"));

  // The learner's own version 3 has other weights: a conflict, not applied. Version 4 is.
  Publish(13);
  ASSERT_TRUE(WaitForRejects("version_conflict", 1)) << Stderr();
  ExpectDrivingOn(3);
  Publish(14);
  ASSERT_TRUE(WaitForApplied(4)) << Stderr();
  ASSERT_TRUE(WaitForRecorded(4)) << Stderr();
  EXPECT_NE(actor::LoadPolicyState(StateDir().string()).weights_sha256, recorded_sha);
  ExpectDrivingOn(4);
  EXPECT_EQ(Metric("rpl_actor_policy_rejects_total", {{"reason", "stored_state"}}), 0.0);
  EXPECT_EQ(Metric("rpl_actor_policy_state_write_errors_total"), 0.0);
  StopActorCleanly();

  const double ms = absl::ToDoubleMilliseconds(to_first_step);
  std::printf(
      "actor-state-result restart_to_first_step_ms %.0f run_actor_to_first_step_ms %lld "
      "on_version 3\n",
      ms, static_cast<long long>(run_actor_ms));
  RecordProperty("restart_to_first_step_ms", absl::StrCat(static_cast<int64_t>(ms)));
  RecordProperty("run_actor_to_first_step_ms", absl::StrCat(run_actor_ms));
}

// How a test damages the state file.
enum class Damage { kTruncated, kFlippedMessageByte, kFlippedHeaderByte, kBadSignature };

struct DamageCase {
  const char* name;
  Damage damage;
  const char* reason;     // the counted rejection
  const char* log;        // in the log line, after the file name
  bool version_readable;  // the recorded number still refuses older versions
};

void PrintTo(const DamageCase& c, std::ostream* os) { *os << c.name; }

class ActorStateDamageTest : public ActorStateTest,
                             public ::testing::WithParamInterface<DamageCase> {};

// (b) A damaged state file (version 3 recorded): the actor starts on the source policy, counts
// one rejection, names the file and what is wrong, does not crash; it keeps refusing versions
// older than 3 when the header still says 3, and takes the learner's version 2 otherwise.
TEST_P(ActorStateDamageTest, FallsBackToTheSourcePolicyAndCountsTheRejection) {
  const DamageCase& c = GetParam();
  // The record of version 3 as the actor writes it, from a learner of the same key.
  StartLearner({1, 2, 3});
  if (HasFatalFailure()) return;
  rpl::v1::PolicyVersion v3 = Message(3);
  if (c.damage == Damage::kBadSignature) {
    // The manifest altered after signing: a replayed record with another residual flag.
    v3.set_residual_active(false);
  }
  ASSERT_TRUE(actor::PrepareStateDir(StateDir().string()).ok());
  ASSERT_TRUE(actor::SavePolicyState(StateDir().string(), v3).ok());
  const std::string file = actor::PolicyStatePath(StateDir().string());
  std::string bytes = ReadFile(file);
  const size_t header = bytes.find("header_sha256 ");
  ASSERT_NE(header, std::string::npos);
  switch (c.damage) {
    case Damage::kTruncated:
      bytes.resize(bytes.size() - 100);
      break;
    case Damage::kFlippedMessageByte:
      bytes[bytes.size() - 200] ^= 0x10;
      break;
    case Damage::kFlippedHeaderByte:
      bytes[header - 3] ^= 0x01;  // a digit of message_sha256
      break;
    case Damage::kBadSignature:
      break;
  }
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;

  // A learner without versions yet: the first step is the source policy's.
  StartLearner({});
  if (HasFatalFailure()) return;
  ASSERT_TRUE(StartActor(StateDir().string()));
  EXPECT_EQ(FirstStepVersion(), 0) << Stderr();
  ASSERT_TRUE(WaitForRejects(c.reason, 1)) << Stderr();
  Publish(11);
  Publish(12);
  EXPECT_EQ(Rejects(c.reason), 1.0);
  EXPECT_EQ(Metric("rpl_actor_policy_restored_version"), 0.0);
  const std::string log = Stderr();
  EXPECT_THAT(log, HasSubstr(absl::StrCat("rejected stored policy state (reason ", c.reason,
                                          "): ", file, ": ", c.log)));
  if (c.version_readable) {
    ASSERT_TRUE(WaitForRejects("older_version", 1)) << Stderr();
    EXPECT_THAT(log, HasSubstr("until the learner sends a version newer than (or equal to) 3"));
    ExpectDrivingOn(0);
  } else {
    EXPECT_THAT(log, HasSubstr("the recorded version number is unreadable"));
    ASSERT_TRUE(WaitForApplied(2)) << Stderr();
    ExpectDrivingOn(2);
  }
  StopActorCleanly();
}

INSTANTIATE_TEST_SUITE_P(
    Damages, ActorStateDamageTest,
    ::testing::Values(DamageCase{"Truncated", Damage::kTruncated, "stored_state",
                                 "truncated: the header says", true},
                      DamageCase{"FlippedMessageByte", Damage::kFlippedMessageByte, "stored_state",
                                 "the stored message of policy version 3 is damaged", true},
                      DamageCase{"FlippedHeaderByte", Damage::kFlippedHeaderByte, "stored_state",
                                 "the header is damaged", false},
                      DamageCase{"BadSignature", Damage::kBadSignature, "bad_signature",
                                 "policy version 3: the signature does not verify", true}),
    [](const ::testing::TestParamInfo<DamageCase>& info) { return info.param.name; });

// (c) No state dir: today's behaviour. A restarted actor starts on the source policy and takes
// whatever the learner serves, an older version included; nothing is written.
TEST_F(ActorStateTest, WithoutAStateDirARestartStartsFromTheSourcePolicy) {
  StartLearner({1, 2, 3});
  if (HasFatalFailure()) return;
  ASSERT_TRUE(StartActor(""));
  ASSERT_TRUE(WaitForApplied(3)) << Stderr();
  KillActor();
  if (HasFatalFailure()) return;
  StartLearner({});
  if (HasFatalFailure()) return;
  ASSERT_TRUE(StartActor(""));
  EXPECT_EQ(FirstStepVersion(), 0) << Stderr();
  Publish(11);
  Publish(12);
  ASSERT_TRUE(WaitForApplied(2)) << Stderr();
  ExpectDrivingOn(2);
  EXPECT_EQ(Rejects("older_version"), 0.0);
  EXPECT_THAT(Stderr(), HasSubstr("state dir (none: nothing kept across restarts)"));
  for (const fs::directory_entry& e : fs::recursive_directory_iterator(dir_)) {
    EXPECT_NE(e.path().filename(), actor::kPolicyStateFileName) << e.path();
  }
  StopActorCleanly();
}

}  // namespace
}  // namespace rpl
