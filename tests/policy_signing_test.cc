// Signed policy delivery and the safety envelope, end to end: rpl-actor as a real process
// trusting a key written by WriteNewKeyPair, fed over real gRPC (127.0.0.1:0) by an in-test
// PolicyService that streams exactly the messages a test gives it — versions signed by a real
// signing PolicyStore, some of them then tampered with, replayed or re-signed, as a compromised
// or confused server (or a man in the middle) would send them — and an in-test replay ingest
// (real Cyclone DDS on loopback, own domain and topic) so that the vehicles drive. The actor's
// Prometheus endpoint is scraped over HTTP.
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "common/policy_manifest.h"
#include "common/sha256.h"
#include "common/signing.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"
#include "rpl/v1/policy.grpc.pb.h"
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

// The manifest of a message, as the vehicle rebuilds it.
PolicyManifest ManifestOf(const rpl::v1::PolicyVersion& m) {
  PolicyManifest out;
  out.version = m.version();
  out.create_time_unix_ms = m.create_time_unix_ms();
  out.agent_kind = m.agent_kind() == rpl::v1::AGENT_KIND_RL ? "rl" : "rpl";
  out.layer_sizes.assign(m.layer_sizes().begin(), m.layer_sizes().end());
  out.weights_sha256 = m.weights_sha256();
  out.weights_size_bytes = m.weights_size_bytes();
  out.residual_active = m.residual_active();
  out.rollback = m.rollback();
  out.rollback_to_version = m.rollback_to_version();
  return out;
}

// Signs `m` again, as it now is, with `key`.
void Resign(const SigningKey& key, rpl::v1::PolicyVersion* m) {
  PolicyManifest manifest = ManifestOf(*m);
  auto sig = SignManifest(key, &manifest);
  ASSERT_TRUE(sig.ok()) << sig.status();
  m->set_signature(*sig);
  m->set_signing_key_id(manifest.key_id);
}

// Replaces the first float equal to `sentinel` in the weight bytes by NaN and repairs the
// file's FNV-1a checksum (its last 8 bytes) and the digest: a well-formed policy file with a
// non-finite parameter, as no PolicyStore would publish one.
void PoisonWeights(float sentinel, rpl::v1::PolicyVersion* m) {
  std::string w = m->weights();
  char pattern[4];
  std::memcpy(pattern, &sentinel, 4);
  const size_t at = w.find(std::string(pattern, 4));
  ASSERT_NE(at, std::string::npos);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&w[at], &nan, 4);
  uint64_t h = 14695981039346656037ull;
  for (size_t i = 0; i < w.size() - 8; ++i) {
    h ^= static_cast<unsigned char>(w[i]);
    h *= 1099511628211ull;
  }
  std::memcpy(&w[w.size() - 8], &h, 8);
  m->set_weights(w);
  m->set_weights_sha256(Sha256Hex(w));
  m->set_weights_size_bytes(w.size());
}

// A PolicyService whose WatchPolicies streams the script, in order, to every stream (whatever
// after_version says), then waits for more until the client cancels or Stop().
class ScriptedPolicyService final : public rpl::v1::PolicyService::Service {
 public:
  void Add(const rpl::v1::PolicyVersion& m) {
    std::lock_guard<std::mutex> lock(mu_);
    script_.push_back(m);
  }
  void Stop() {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  grpc::Status WatchPolicies(grpc::ServerContext* context, const rpl::v1::WatchPoliciesRequest*,
                             grpc::ServerWriter<rpl::v1::PolicyVersion>* writer) override {
    size_t sent = 0;
    while (!context->IsCancelled()) {
      std::optional<rpl::v1::PolicyVersion> next;
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (stopping_) break;
        if (sent < script_.size()) next = script_[sent];
      }
      if (next) {
        if (!writer->Write(*next)) break;
        ++sent;
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
    return grpc::Status(grpc::StatusCode::UNAVAILABLE, "scripted server stopping");
  }

 private:
  std::mutex mu_;
  std::vector<rpl::v1::PolicyVersion> script_;
  bool stopping_ = false;
};

class PolicySigningTest : public testing_dds::DdsFilesTest, protected testing_actor::ActorMetricsReader {
 protected:
  void SetUp() override {
    SetUpDdsFiles("policy_signing");
    auto key = WriteNewKeyPair((dir_ / "keys").string());
    ASSERT_TRUE(key.ok()) << key.status();
    key_ = std::make_shared<const SigningKey>(*std::move(key));
    auto store = learner::PolicyStore::Open({.signing_key = key_});
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = *std::move(store);

    auto replay = testing_actor::StartTestReplay(domain_id_, topic_,
                                                 testing_actor::kRplObservationSize, kLength);
    ASSERT_TRUE(replay.ok()) << replay.status();
    table_ = std::move(replay->table);
    ingest_ = std::move(replay->ingest);

    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port_);
    builder.RegisterService(&service_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    ASSERT_GT(port_, 0);
  }
  void TearDown() override {
    if (child_.Running()) {
      child_.Signal(SIGTERM);
      child_.Wait(absl::Seconds(10));
    }
    service_.Stop();
    if (server_) server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    if (ingest_) ingest_->Stop();
    fs::remove_all(dir_);
  }

  // A signed version from the store, as the policy service would send it.
  rpl::v1::PolicyVersion Publish(const learner::AgentPolicy& p) {
    auto published = store_->Publish(p);
    EXPECT_TRUE(published.ok()) << published.status();
    rpl::v1::PolicyVersion m;
    learner::ToProto(**published, true, &m);
    return m;
  }

  // Starts rpl-actor (2 vehicles, 50 x real time); returns its metrics address.
  std::string StartActor(const std::string& extra) {
    const fs::path route = dir_ / "route.csv";
    testing_actor::WriteShortRoute(route, 40, 0);
    const fs::path config = dir_ / "actor.yaml";
    std::ofstream(config) << "actor_id: s0\nvehicles: " << kVehicles << "\nagent: rpl\n"
                          << "policy_address: 127.0.0.1:" << port_ << "\n"
                          << "policy_public_keys: ['"
                          << (dir_ / "keys" / kPublicKeyFileName).string()
                          << "']\nmetrics_address: 127.0.0.1:0\n"
                          << "dds:\n  domain_id: " << domain_id_ << "\n  topic: " << topic_
                          << "\n  telemetry_topic: " << topic_ << "_telemetry\n"
                          << "chunk_steps: 10\nroutes: ['" << route.string() << "']\n"
                          << "realtime_factor: 50\nseed: 5\n"
                          << extra;
    child_.Spawn({RPL_ACTOR, "--config", config.string()}, (dir_ / "stderr.txt").string());
    const std::string line = child_.WaitForPrefix("metrics on ", absl::Seconds(10));
    EXPECT_FALSE(line.empty()) << ReadFile(dir_ / "stderr.txt");
    return line.size() > 11 ? line.substr(11) : "";
  }

  bool WaitForApplied(uint64_t version) {
    return child_.WaitForExactLine("applied policy version " + std::to_string(version),
                                   absl::Seconds(10));
  }
  // Every vehicle's version gauge equals `version`, and the vehicles keep driving.
  void ExpectDrivingOn(uint64_t version) {
    const double steps = Metric("rpl_vehicle_steps_total", {{"vehicle", "s0-v0"}});
    absl::SleepFor(absl::Milliseconds(300));
    EXPECT_GT(Metric("rpl_vehicle_steps_total", {{"vehicle", "s0-v0"}}), steps);
    EXPECT_EQ(Metric("rpl_actor_policy_version"), static_cast<double>(version));
    for (int i = 0; i < kVehicles; ++i) {
      const std::string v = "s0-v" + std::to_string(i);
      EXPECT_EQ(Metric("rpl_vehicle_policy_version", {{"vehicle", v}}),
                static_cast<double>(version))
          << v;
    }
  }
  std::string Stderr() { return ReadFile(dir_ / "stderr.txt"); }

  std::shared_ptr<const SigningKey> key_;
  std::unique_ptr<learner::PolicyStore> store_;
  std::unique_ptr<replay::Table> table_;
  std::unique_ptr<replay::ExperienceIngest> ingest_;
  ScriptedPolicyService service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  Child child_;
};

TEST_F(PolicySigningTest, RejectsEachBadVersionByReasonAndKeepsTheLastGoodOne) {
  metrics_ = StartActor("");
  ASSERT_FALSE(metrics_.empty());
  // Version 1, signed: applied.
  const rpl::v1::PolicyVersion v1 = Publish(SmallPolicy(1));
  service_.Add(v1);
  ASSERT_TRUE(WaitForApplied(1)) << Stderr();

  // Version 2: one byte of the weights flipped (digest made consistent): the signature fails.
  rpl::v1::PolicyVersion v2 = Publish(SmallPolicy(2));
  std::string w = v2.weights();
  w[w.size() / 2] ^= 1;
  v2.set_weights(w);
  v2.set_weights_sha256(Sha256Hex(w));
  // Version 3: unsigned. Version 4: signed over a NaN parameter. Version 5: the manifest
  // altered after signing (residual flag). Version 6: signed by an untrusted key.
  rpl::v1::PolicyVersion v3 = Publish(SmallPolicy(3));
  v3.clear_signature();
  v3.clear_signing_key_id();
  learner::AgentPolicy poisoned = SmallPolicy(4);
  poisoned.actor.mutable_biases(1)(3) = 12345.678f;
  rpl::v1::PolicyVersion v4 = Publish(poisoned);
  PoisonWeights(12345.678f, &v4);
  Resign(*key_, &v4);
  rpl::v1::PolicyVersion v5 = Publish(SmallPolicy(5));
  v5.set_residual_active(false);
  rpl::v1::PolicyVersion v6 = Publish(SmallPolicy(6));
  Resign(*SigningKey::Generate(), &v6);
  for (const auto* m : {&v2, &v3, &v4, &v5, &v6}) service_.Add(*m);
  EXPECT_TRUE(WaitForRejects("unknown_key", 1)) << Stderr();
  EXPECT_EQ(Rejects("bad_signature"), 2.0);  // versions 2 and 5
  EXPECT_EQ(Rejects("unsigned"), 1.0);
  EXPECT_EQ(Rejects("non_finite"), 1.0);
  EXPECT_EQ(Rejects("unknown_key"), 1.0);
  ExpectDrivingOn(1);
  const std::string log = Stderr();
  EXPECT_THAT(log, HasSubstr("rejected policy (reason bad_signature): policy version 2"));
  EXPECT_THAT(log, HasSubstr("rejected policy (reason unsigned): policy version 3"));
  EXPECT_THAT(log, HasSubstr("rejected policy (reason non_finite): policy version 4"));
  EXPECT_THAT(log, HasSubstr("rejected policy (reason bad_signature): policy version 5"));
  EXPECT_THAT(log, HasSubstr("rejected policy (reason unknown_key): policy version 6"));

  // Version 7, good: applied. Then a replay of version 1 (validly signed, but old) is refused,
  // a signed rollback to version 1's weights (version 8) is applied, and replays of version 7
  // and of another signed version 8 are refused.
  service_.Add(Publish(SmallPolicy(7)));
  ASSERT_TRUE(WaitForApplied(7)) << Stderr();
  service_.Add(v1);
  ASSERT_TRUE(WaitForRejects("older_version", 1)) << Stderr();
  ExpectDrivingOn(7);
  auto rollback = store_->PublishRollback(1);
  ASSERT_TRUE(rollback.ok()) << rollback.status();
  rpl::v1::PolicyVersion v8;
  learner::ToProto(**rollback, true, &v8);
  service_.Add(v8);
  ASSERT_TRUE(WaitForApplied(8)) << Stderr();
  EXPECT_THAT(Stderr(), HasSubstr("policy version 8 is a signed rollback to the weights of "
                                  "version 1"));
  auto v7 = store_->Get(7);
  ASSERT_TRUE(v7.ok());
  rpl::v1::PolicyVersion replay7;
  learner::ToProto(**v7, true, &replay7);
  service_.Add(replay7);
  // Another version 8 (a second signing store of the same key), other bytes.
  auto twin = *learner::PolicyStore::Open({.signing_key = key_});
  for (int i = 0; i < 8; ++i) ASSERT_TRUE(twin->Publish(SmallPolicy(100 + i)).ok());
  rpl::v1::PolicyVersion conflict;
  learner::ToProto(*twin->Latest(), true, &conflict);
  service_.Add(conflict);
  EXPECT_TRUE(WaitForRejects("version_conflict", 1)) << Stderr();
  EXPECT_EQ(Rejects("older_version"), 2.0);
  ExpectDrivingOn(8);
  EXPECT_EQ(Metric("rpl_actor_policy_versions_applied_total"), 3.0);

  ASSERT_TRUE(child_.Signal(SIGTERM));
  child_.ReadToEnd(absl::Seconds(15));
  EXPECT_EQ(child_.Wait(absl::Seconds(10)), 0) << Stderr();
}

TEST_F(PolicySigningTest, TheEnvelopeHoldsASaturatedResidualInsideItsBounds) {
  metrics_ = StartActor(
      "noise: false\nsafety:\n  max_residual_torque_nm: 1500\n  min_torque_nm: -20000\n"
      "  max_torque_nm: 2500\n");
  ASSERT_FALSE(metrics_.empty());
  // Huge output biases: the torque mean saturates at +1 and the gear logits say "up", and the
  // policy's own controller scales the residual to a million N*m.
  learner::AgentPolicy wild = SmallPolicy(9);
  const int out = wild.actor.num_layers() - 1;
  wild.actor.mutable_biases(out)(0) = 1e4f;
  wild.actor.mutable_biases(out)(4) = 1e4f;
  wild.controller.rpl_torque_scale_nm = 1e6;
  service_.Add(Publish(wild));
  ASSERT_TRUE(WaitForApplied(1)) << Stderr();
  const absl::Time deadline = absl::Now() + absl::Seconds(10);
  while (Metric("rpl_actor_safety_clamps_total", {{"bound", "residual"}}) < 50 &&
         absl::Now() < deadline) {
    absl::SleepFor(absl::Milliseconds(50));
  }
  EXPECT_GE(Metric("rpl_actor_safety_clamps_total", {{"bound", "residual"}}), 50.0);
  EXPECT_GT(Metric("rpl_actor_safety_clamps_total", {{"bound", "torque"}}), 0.0);
  // Whatever the weights say: the residual and the applied torque stayed inside the envelope.
  const double residual = Metric("rpl_actor_peak_torque_nm", {{"what", "residual"}});
  const double applied = Metric("rpl_actor_peak_torque_nm", {{"what", "applied"}});
  EXPECT_GT(residual, 1000.0);
  EXPECT_LE(residual, 1500.0 + 1e-6);
  EXPECT_LE(applied, 20000.0 + 1e-6);
  ExpectDrivingOn(1);
}

TEST_F(PolicySigningTest, APolicyOlderThanTheMaxAgeGivesWayToTheSource) {
  metrics_ = StartActor("safety:\n  max_policy_age_s: 1.5\n");
  ASSERT_FALSE(metrics_.empty());
  EXPECT_EQ(Metric("rpl_actor_policy_fallback"), 0.0);
  service_.Add(Publish(SmallPolicy(1)));
  ASSERT_TRUE(WaitForApplied(1)) << Stderr();
  ASSERT_TRUE(child_.WaitForExactLine("fallback to the source policy (version 1 expired)",
                                      absl::Seconds(10)))
      << Stderr();
  EXPECT_EQ(Metric("rpl_actor_policy_fallback"), 1.0);
  EXPECT_EQ(Metric("rpl_actor_policy_fallbacks_total"), 1.0);
  ExpectDrivingOn(0);
  EXPECT_THAT(Stderr(), HasSubstr("policy version 1 is older than safety.max_policy_age_s"));

  // A version that arrives already too old (signed, created an hour ago) is not applied.
  rpl::v1::PolicyVersion stale = Publish(SmallPolicy(2));
  stale.set_create_time_unix_ms(stale.create_time_unix_ms() - 3600 * 1000);
  Resign(*key_, &stale);
  service_.Add(stale);
  ASSERT_TRUE(WaitForRejects("expired", 1)) << Stderr();
  ExpectDrivingOn(0);
  // A fresh one is.
  service_.Add(Publish(SmallPolicy(3)));
  ASSERT_TRUE(WaitForApplied(3)) << Stderr();
  EXPECT_EQ(Metric("rpl_actor_policy_fallback"), 0.0);
}

}  // namespace
}  // namespace rpl
