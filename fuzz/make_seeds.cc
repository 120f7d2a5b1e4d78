// rpl_fuzz_seeds OUT_DIR: writes the seed inputs of the binary-format targets, valid encodings
// made by the project's own writers, into OUT_DIR/TARGET/ (fuzz/corpus/ holds its output;
// rerun it when a format changes). The text targets' seeds are copies of data/ and
// deploy/config/ files.
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "actor/policy_state.h"
#include "common/sha256.h"
#include "learner/mpo_learner.h"
#include "policy/agent_policy.h"
#include "policy/weights.h"
#include "replay/table.h"
#include "rpl/v1/policy.pb.h"
#include "rpl/v1/replay.pb.h"

namespace fs = std::filesystem;

namespace {

std::string out_dir;

void Write(const std::string& target, const std::string& name, const std::string& bytes) {
  fs::create_directories(out_dir + "/" + target);
  std::ofstream(out_dir + "/" + target + "/" + name, std::ios::binary) << bytes;
}

std::string Read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

rpl::policy::AgentPolicy SmallPolicy(rpl::policy::AgentKind kind, rpl::policy::ObservationMode mode,
                                     uint64_t seed) {
  rpl::policy::AgentPolicy p;
  p.kind = kind;
  p.actor = *rpl::policy::Mlp::Create(
      {rpl::policy::ObservationSize(kind, mode), 4, rpl::policy::kHeadSize}, {.seed = seed});
  return p;
}

}  // namespace

// weights, policy_version, policy_state: policy files of both agent kinds on both states.
bool WritePolicySeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // weights, policy_version: policy files of both agent kinds, on both states (the paper's
  // keep the names they had before the eco_assist state).
  for (AgentKind kind : {AgentKind::kRpl, AgentKind::kRl})
    for (ObservationMode mode : {ObservationMode::kPaper, ObservationMode::kEcoAssist}) {
      const uint64_t version = kind == AgentKind::kRpl ? 7 : 3;
      const std::string name = std::string(rpl::policy::AgentKindName(kind)) +
                               (mode == ObservationMode::kPaper
                                    ? ""
                                    : "_" + std::string(rpl::policy::ObservationModeName(mode)));
      const std::string bytes = *rpl::policy::SerializeWeights(
          rpl::policy::PolicyToWeights(SmallPolicy(kind, mode, 1), version));
      Write("weights", name + ".rplw", bytes);
      rpl::v1::PolicyVersion m;
      m.set_version(version);
      m.set_create_time_unix_ms(1700000000000);
      m.set_agent_kind(kind == AgentKind::kRpl ? rpl::v1::AGENT_KIND_RPL : rpl::v1::AGENT_KIND_RL);
      for (int64_t s : {int64_t{rpl::policy::ObservationSize(kind, mode)}, int64_t{4},
                        int64_t{rpl::policy::kHeadSize}}) {
        m.add_layer_sizes(s);
      }
      m.set_weights(bytes);
      m.set_weights_sha256(rpl::Sha256Hex(bytes));
      m.set_residual_active(true);
      m.set_weights_size_bytes(bytes.size());
      // First byte: 0 keeps the advertised digest, 1 replaces it with the true one.
      Write("policy_version", name + "_as_sent", std::string(1, '\0') + m.SerializeAsString());
      Write("policy_version", name + "_digest_fixed", std::string(1, '\1') + m.SerializeAsString());
      // policy_state: the actor's state file as SavePolicyState writes it (mode 0), and the same
      // message under a header the target writes itself (mode 1: 8 bytes of version first).
      const std::string state_dir = out_dir + "/.state_" + name;
      if (rpl::actor::PrepareStateDir(state_dir).ok() &&
          rpl::actor::SavePolicyState(state_dir, m).ok()) {
        Write("policy_state", name + "_saved",
              std::string(1, '\0') + Read(rpl::actor::PolicyStatePath(state_dir)));
        fs::remove_all(state_dir);
      }
      std::string versioned(8, '\0');
      std::memcpy(versioned.data(), &version, 8);
      Write("policy_state", name + "_message",
            std::string(1, '\1') + versioned + m.SerializeAsString());
    }
  return true;
}

// weights, learner_checkpoint: a learner checkpoint (its networks file holds four networks).
bool WriteLearnerCheckpointSeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // A learner checkpoint's networks file holds four networks.
  {
    rpl::learner::MpoConfig c;
    c.hidden_sizes = {8};
    c.num_samples = 4;
    c.seed = 3;
    auto learner = *rpl::learner::MpoLearner::Create(2, c, false);
    const std::string dir = out_dir + "/.learner_tmp";
    if (!learner->Save(dir).ok()) return false;
    const std::string networks = Read(dir + "/networks.rplw");
    Write("weights", "learner_networks.rplw", networks);
    // First byte: 0 the input is learner_state.bin, 1 it is networks.rplw.
    Write("learner_checkpoint", "state", std::string(1, '\0') + Read(dir + "/learner_state.bin"));
    Write("learner_checkpoint", "networks", std::string(1, '\1') + networks);
    fs::remove_all(dir);
  }
  return true;
}

// table_checkpoint: tables of spec {4, 11} (empty, and holding 3 sequences).
bool WriteTableSeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // table_checkpoint: tables of spec {4, 11} (empty, and holding 3 sequences).
  for (int n : {0, 3}) {
    rpl::replay::TableOptions o;
    o.max_size = 64;
    o.spec = {4, 11};
    auto table = *rpl::replay::Table::Create(o);
    for (int i = 0; i < n; ++i) {
      rpl::replay::Sequence s;
      s.length = 4;
      s.width = 11;
      s.data.assign(44, 0.1f * i);
      s.source = "truck-" + std::to_string(i);
      if (!table->Insert(std::move(s), absl::ZeroDuration()).ok()) return false;
    }
    const std::string path = out_dir + "/table_" + std::to_string(n) + ".tmp";
    if (!table->Save(path).ok()) return false;
    Write("table_checkpoint", "table_" + std::to_string(n) + ".ckpt", Read(path));
    fs::remove(path);
  }
  return true;
}

// replay_requests: first byte 0 Sample, 1 GetInfo; then the request.
bool WriteReplayRequestSeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // replay_requests: first byte 0 Sample, 1 GetInfo; then the request.
  {
    rpl::v1::SampleRequest r;
    r.set_sequence_length(16);
    r.set_batch_size_transitions(32);
    r.set_max_batches(1);
    Write("replay_requests", "sample", std::string(1, '\0') + r.SerializeAsString());
    r.set_sequence_width(11);
    Write("replay_requests", "sample_width", std::string(1, '\0') + r.SerializeAsString());
    r.set_sequence_length(8);
    Write("replay_requests", "sample_bad_length", std::string(1, '\0') + r.SerializeAsString());
    Write("replay_requests", "get_info", std::string(1, '\1'));
  }
  return true;
}

// policy_requests: first byte 0 GetLatestPolicy, 1 GetPolicy, 2 CheckForUpdate,
// 3 ListVersions, 4 WatchPolicies; then the request.
bool WritePolicyRequestSeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // policy_requests: first byte 0 GetLatestPolicy, 1 GetPolicy, 2 CheckForUpdate,
  // 3 ListVersions, 4 WatchPolicies; then the request.
  {
    rpl::v1::GetLatestPolicyRequest latest;
    latest.set_vehicle_id("truck-0");
    Write("policy_requests", "get_latest", std::string(1, '\0') + latest.SerializeAsString());
    rpl::v1::GetPolicyRequest get;
    get.set_version(2);
    get.set_vehicle_id("truck-0");
    Write("policy_requests", "get", std::string(1, '\1') + get.SerializeAsString());
    rpl::v1::CheckForUpdateRequest check;
    check.set_vehicle_id("truck-0");
    check.set_current_version(1);
    Write("policy_requests", "check", std::string(1, '\2') + check.SerializeAsString());
    rpl::v1::ListVersionsRequest list;
    list.set_max_versions(2);
    Write("policy_requests", "list", std::string(1, '\3') + list.SerializeAsString());
    rpl::v1::WatchPoliciesRequest watch;
    watch.set_vehicle_id("truck-0");
    watch.set_after_version(1);
    Write("policy_requests", "watch", std::string(1, '\4') + watch.SerializeAsString());
  }
  return true;
}

// dds_chunk: the target builds chunks from any bytes; a few fixed pseudo-random inputs.
bool WriteDdsChunkSeeds() {
  using rpl::policy::AgentKind;
  using rpl::policy::ObservationMode;
  // dds_chunk: the target builds chunks from any bytes; a few fixed pseudo-random inputs.
  std::mt19937 rng(1);
  for (int i = 0; i < 4; ++i) {
    std::string bytes(256 << i, '\0');
    for (char& ch : bytes) ch = static_cast<char>(rng());
    Write("dds_chunk", "random_" + std::to_string(i), bytes);
  }
  return true;
}

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUT_DIR\n", argv[0]);
    return 2;
  }
  out_dir = argv[1];
  if (!WritePolicySeeds()) return 1;
  if (!WriteLearnerCheckpointSeeds()) return 1;
  if (!WriteTableSeeds()) return 1;
  if (!WriteReplayRequestSeeds()) return 1;
  if (!WritePolicyRequestSeeds()) return 1;
  if (!WriteDdsChunkSeeds()) return 1;
  return 0;
}
