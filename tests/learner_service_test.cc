// rpl-learner as a process against rpl-replay as a process: experience written over real
// Cyclone DDS on loopback (this process's own CYCLONEDDS_URI file, per-test domain ids) into the
// replay service, the learner sampling it over gRPC, publishing versions that a vehicle's
// PolicyClient fetches and verifies, its Prometheus endpoint scraped, SIGTERM, checkpoint and
// resume; strict configs, an unreachable replay service and corrupt checkpoints.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "actor/experience_writer.h"
#include "actor/policy_client.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "gtest/gtest.h"
#include "learner/policy_store.h"
#include "replay/replay_client.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;

constexpr int kLength = 16;
constexpr int kVehicles = 4;
constexpr int kStepsPerVehicle = 301;       // 20 sequences of 16 steps each (sharing one step)
constexpr int kSequences = kVehicles * 19;  // at least (the final state may add one)

// "published version N at update U" -> {N, U}; {0, -1} for another line.
std::pair<uint64_t, int64_t> ParsePublished(const std::string& line) {
  unsigned long long n = 0;
  long long u = -1;
  if (std::sscanf(line.c_str(), "published version %llu at update %lld", &n, &u) != 2) {
    return {0, -1};
  }
  return {n, u};
}

// The "updates N" entry of the learner's checkpoint state; -1 when missing.
int64_t CheckpointUpdates(const fs::path& out_dir) {
  std::ifstream in(out_dir / "checkpoint" / "learner_service_state.txt");
  std::string key;
  int64_t v = -1;
  while (in >> key) {
    if (key == "updates") {
      in >> v;
      return v;
    }
    std::string skip;
    in >> skip;
  }
  return -1;
}

class LearnerServiceTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dds_config_ = new std::string(testing_dds::UseLoopbackDdsConfig("rpl_learner_dds"));
  }
  static void TearDownTestSuite() {
    fs::remove(*dds_config_);
    delete dds_config_;
    dds_config_ = nullptr;
  }

  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    domain_id_ = testing_dds::DomainIdForCurrentTest("learner_service.");
    topic_ = "rpl_learner_test_" + std::to_string(getpid());
    dir_ = fs::path(::testing::TempDir()) /
           ("rpl_learner_" + std::to_string(getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    out_dir_ = dir_ / "learner";
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Stderr(const std::string& name) { return ReadFile((dir_ / name).string()); }

  // The learner's config: small networks, the given replay address and extra lines.
  std::string WriteLearnerConfig(const std::string& replay_address, const std::string& extra = "",
                                 const std::string& name = "learner.yaml") {
    const fs::path p = dir_ / name;
    std::ofstream f(p);
    f << "agent: rpl\n";
    if (!replay_address.empty()) f << "replay_address: " << replay_address << "\n";
    f << "listen_address: 127.0.0.1:0\nmetrics_address: 127.0.0.1:0\n"
      << "out_dir: " << out_dir_.string() << "\n"
      << "batch_transitions: 240\nsequence_length: " << kLength << "\n"
      << "publish_every_updates: 5\ncheckpoint_every_updates: 10\nmax_updates: 0\n"
      << "critic_loss_threshold: 0.1\ncritic_loss_ema_rate: 0.05\nseed: 3\n"
      << "mpo:\n  hidden_sizes: [32, 32]\n  num_samples: 8\n"
      << extra;
    return p.string();
  }

  // Starts rpl-learner; returns its PolicyService and metrics addresses ("" when it did not
  // print them).
  std::pair<std::string, std::string> StartLearner(Child* child, const std::string& config,
                                                   const std::string& stderr_name) {
    EXPECT_TRUE(child->Spawn({RPL_LEARNER, "--config", config}, (dir_ / stderr_name).string()));
    const std::string listen = child->ReadLine(absl::Seconds(15));
    const std::string metrics = child->ReadLine(absl::Seconds(5));
    const std::string lp = "listening on ", mp = "metrics on ";
    EXPECT_EQ(listen.rfind(lp, 0), 0u)
        << "stdout: '" << listen << "', stderr: " << Stderr(stderr_name);
    EXPECT_EQ(metrics.rfind(mp, 0), 0u) << "stdout: '" << metrics << "'";
    return {listen.rfind(lp, 0) == 0 ? listen.substr(lp.size()) : "",
            metrics.rfind(mp, 0) == 0 ? metrics.substr(mp.size()) : ""};
  }

  // Starts rpl-replay on this test's DDS domain and returns its address.
  std::string StartReplay(Child* child, const std::string& listen_address = "127.0.0.1:0") {
    const fs::path p = dir_ / "replay.yaml";
    std::ofstream(p) << "listen_address: " << listen_address << "\n"
                     << "dds:\n  domain_id: " << domain_id_ << "\n  topic: " << topic_ << "\n"
                     << "agent: rpl\nsequence_length: " << kLength << "\ndiscount: 0.99\n"
                     << "table:\n  max_size: 10000\n  seed: 1\n"
                     << "rate_limiter:\n  min_size_to_sample: 16\n";
    EXPECT_TRUE(child->Spawn({RPL_REPLAY, "--config", p.string()}, (dir_ / "replay.err").string()));
    const std::string line = child->ReadLine(absl::Seconds(10));
    const std::string prefix = "listening on ";
    EXPECT_EQ(line.rfind(prefix, 0), 0u)
        << "stdout: '" << line << "', stderr: " << Stderr("replay.err");
    return line.rfind(prefix, 0) == 0 ? line.substr(prefix.size()) : "";
  }

  // Writes kVehicles episodes of a truck-like stream (smooth observations, small residual
  // torques, all three gear choices) and waits until the replay service holds them.
  void FeedReplay(const std::string& replay_address) {
    actor::ExperienceWriterOptions wo;
    wo.domain_id = domain_id_;
    wo.topic = topic_;
    wo.chunk_steps = 25;
    wo.match_timeout = absl::Seconds(10);
    auto writer = actor::ExperienceWriter::Create(wo);
    ASSERT_TRUE(writer.ok()) << writer.status();
    for (int v = 1; v <= kVehicles; ++v) {
      for (int t = 0; t < kStepsPerVehicle; ++t) {
        actor::ExperienceStepRecord s;
        const double phase = 0.02 * t + 0.7 * v;
        s.observation = {static_cast<float>(0.5 + 0.4 * std::sin(phase)),
                         static_cast<float>(0.3 * std::cos(phase)),
                         static_cast<float>(0.3 * std::cos(phase + 0.2)),
                         static_cast<float>(-0.5 + 0.1 * ((t / 40) % 10)),
                         static_cast<float>(0.4 * std::sin(2 * phase)),
                         static_cast<float>((t % 9 == 0) ? 1 : 0),
                         // The eco_assist state's gap, closing speed and headway (the default).
                         static_cast<float>(0.4 + 0.1 * std::sin(0.5 * phase)),
                         static_cast<float>(0.05 * std::cos(phase)),
                         static_cast<float>(0.3 + 0.05 * std::sin(0.5 * phase))};
        s.source_torque_nm = 1000.0f;
        s.applied_torque_nm = 1000.0f;
        s.action_torque = static_cast<float>(0.1 * std::sin(3 * phase));
        s.action_gear = t % 3;
        s.log_prob = -1.5f;
        s.reward = static_cast<float>(-0.05 - 0.02 * s.action_torque * s.action_torque);
        s.reward_terms = {0.5f, 0.5f, 0.5f, 0.5f, 0.5f};
        s.done = t == kStepsPerVehicle - 1;
        ASSERT_TRUE((*writer)->Add("truck-" + std::to_string(v), 0, 1, s).ok());
      }
    }
    ASSERT_TRUE((*writer)->Flush().ok());
    ASSERT_TRUE((*writer)->WaitForAcks(absl::Seconds(10)).ok());
    auto client = replay::ReplayClient::Create({.server_address = replay_address});
    ASSERT_TRUE(client.ok());
    const absl::Time deadline = absl::Now() + absl::Seconds(10);
    int64_t size = 0;
    while (absl::Now() < deadline) {
      auto info = (*client)->GetInfo();
      ASSERT_TRUE(info.ok()) << info.status();
      size = info->size();
      if (size >= kSequences) break;
      absl::SleepFor(absl::Milliseconds(20));
    }
    ASSERT_GE(size, kSequences);
  }

  static std::string* dds_config_;
  int domain_id_ = 0;
  std::string topic_;
  fs::path dir_, out_dir_;
};
std::string* LearnerServiceTest::dds_config_ = nullptr;

// A learner on another state than the replay service's (sim.observation paper: rows of 6 + 5
// floats; the service's default eco_assist: 9 + 5) stops at its first sample request, naming
// both widths and its own agent and observation.
TEST_F(LearnerServiceTest, AReplayServiceOfAnotherObservationStopsTheLearnerNamingBoth) {
  Child replay;
  const std::string replay_address = StartReplay(&replay);
  ASSERT_FALSE(replay_address.empty());
  const std::string config =
      WriteLearnerConfig(replay_address, "sim:\n  observation: paper\n", "paper.yaml");
  Child learner;
  ASSERT_FALSE(StartLearner(&learner, config, "paper.err").first.empty());
  EXPECT_EQ(learner.Wait(absl::Seconds(30)), 1) << Stderr("paper.err");
  const std::string err = Stderr("paper.err");
  EXPECT_NE(err.find("rejects the sample request"), std::string::npos) << err;
  EXPECT_NE(err.find("sequence_width (11) differs from the table's (14)"), std::string::npos)
      << err;
  EXPECT_NE(err.find("agent rpl, sim.observation paper: 6 observation floats + 5"),
            std::string::npos)
      << err;
}

TEST_F(LearnerServiceTest, LearnsFromReplayPublishesVersionsAndResumesAfterSigterm) {
  Child replay;
  const std::string replay_address = StartReplay(&replay);
  ASSERT_FALSE(replay_address.empty());
  ASSERT_NO_FATAL_FAILURE(FeedReplay(replay_address));
  const std::string config = WriteLearnerConfig(replay_address);

  uint64_t last_version = 0;
  int64_t checkpointed = 0;
  {
    Child learner;
    const auto [address, metrics_address] = StartLearner(&learner, config, "learner1.err");
    ASSERT_FALSE(address.empty());
    ASSERT_FALSE(metrics_address.empty());
    EXPECT_EQ(ParsePublished(learner.ReadLine(absl::Seconds(5))),
              (std::pair<uint64_t, int64_t>{1, 0}));

    // A vehicle polls: the version advances at least three times, each one verified.
    auto client = actor::PolicyClient::Create(
        {.server_address = address, .vehicle_id = "truck-1", .rpc_timeout = absl::Seconds(5)});
    ASSERT_TRUE(client.ok()) << client.status();
    std::vector<uint64_t> seen;
    const absl::Time deadline = absl::Now() + absl::Seconds(30);
    while (seen.size() < 4 && absl::Now() < deadline) {
      auto p = (*client)->FetchLatest();
      ASSERT_TRUE(p.ok()) << p.status();
      EXPECT_EQ(p->weights_sha256.size(), 64u);
      EXPECT_EQ(p->policy.kind, policy::AgentKind::kRpl);
      if (seen.empty() || p->version != seen.back()) {
        if (!seen.empty()) {
          EXPECT_GT(p->version, seen.back());
        }
        seen.push_back(p->version);
      }
      absl::SleepFor(absl::Milliseconds(5));
    }
    ASSERT_GE(seen.size(), 4u) << Stderr("learner1.err");
    EXPECT_EQ(seen.front(), 1u);

    auto body = HttpGet(metrics_address, "/metrics");
    ASSERT_TRUE(body.ok()) << body.status();
    const auto samples = ParseMetrics(*body);
    EXPECT_GT(FindMetric(samples, "rpl_learner_updates_total").value_or(0), 0);
    EXPECT_GT(FindMetric(samples, "rpl_learner_sampled_transitions_total").value_or(0), 0);
    EXPECT_GE(FindMetric(samples, "rpl_learner_policy_version").value_or(0), 2);
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_critic_loss").has_value());
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_kl_multiplier", {{"which", "gear"}}).has_value());
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_kl", {{"which", "mean"}}).has_value());
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_gear_entropy", {}).has_value());
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_gear_off_source_share", {}).has_value());
    EXPECT_TRUE(FindMetric(samples, "rpl_learner_residual_active").has_value());
    EXPECT_GT(FindMetric(samples, "rpl_policy_api_requests_total",
                         {{"method", "GetLatestPolicy"}, {"code", "OK"}})
                  .value_or(0),
              0);
    EXPECT_GT(
        FindMetric(samples, "rpl_policy_api_response_bytes_total", {{"method", "GetLatestPolicy"}})
            .value_or(0),
        0);

    ASSERT_TRUE(learner.Signal(SIGTERM));
    EXPECT_EQ(learner.Wait(absl::Seconds(20)), 0) << Stderr("learner1.err");
    for (std::string line = learner.ReadLine(absl::Seconds(1)); !line.empty();
         line = learner.ReadLine(absl::Seconds(1))) {
      const auto [n, u] = ParsePublished(line);
      if (n > 0) last_version = n;
    }
    ASSERT_GE(last_version, seen.back());
    checkpointed = CheckpointUpdates(out_dir_);
    EXPECT_GT(checkpointed, 0) << Stderr("learner1.err");
    EXPECT_TRUE(fs::exists(out_dir_ / "checkpoint" / "networks.rplw"));
  }
  {
    // Restarted: the update count continues and the next version number is higher.
    Child learner;
    const auto [address, metrics_address] = StartLearner(&learner, config, "learner2.err");
    ASSERT_FALSE(address.empty());
    const auto [first_version, first_update] = ParsePublished(learner.ReadLine(absl::Seconds(5)));
    EXPECT_EQ(first_version, last_version + 1);
    EXPECT_EQ(first_update, checkpointed);
    const auto [next_version, next_update] = ParsePublished(learner.ReadLine(absl::Seconds(30)));
    EXPECT_GT(next_version, first_version);
    EXPECT_GT(next_update, checkpointed);
    EXPECT_NE(Stderr("learner2.err").find("restored"), std::string::npos);
    ASSERT_TRUE(learner.Signal(SIGINT));
    EXPECT_EQ(learner.Wait(absl::Seconds(20)), 0) << Stderr("learner2.err");
    EXPECT_GT(CheckpointUpdates(out_dir_), checkpointed);
    checkpointed = CheckpointUpdates(out_dir_);
  }
  {
    // max_updates counts across restarts: the learner stops by itself there, checkpointed.
    std::string text = ReadFile(config);
    text.replace(text.find("max_updates: 0"), 14,
                 "max_updates: " + std::to_string(checkpointed + 7));
    const fs::path bounded = dir_ / "bounded.yaml";
    std::ofstream(bounded) << text;
    Child learner;
    ASSERT_FALSE(StartLearner(&learner, bounded.string(), "learner3.err").first.empty());
    EXPECT_EQ(learner.Wait(absl::Seconds(30)), 0) << Stderr("learner3.err");
    EXPECT_EQ(CheckpointUpdates(out_dir_), checkpointed + 7);
  }
  ASSERT_TRUE(replay.Signal(SIGTERM));
  EXPECT_EQ(replay.Wait(absl::Seconds(10)), 0) << Stderr("replay.err");
}

TEST_F(LearnerServiceTest, KeepsLearningAcrossAReplayServiceRestart) {
  std::string replay_address;
  auto replay = std::make_unique<Child>();
  replay_address = StartReplay(replay.get());
  ASSERT_FALSE(replay_address.empty());
  ASSERT_NO_FATAL_FAILURE(FeedReplay(replay_address));
  Child learner;
  ASSERT_FALSE(
      StartLearner(&learner, WriteLearnerConfig(replay_address), "learner.err").first.empty());
  int64_t last_update = -1;
  for (std::string line = learner.ReadLine(absl::Seconds(30)); !line.empty() && last_update <= 0;
       line = learner.ReadLine(absl::Seconds(30))) {
    last_update = ParsePublished(line).second;
  }
  ASSERT_GT(last_update, 0) << Stderr("learner.err");

  // The replay service goes away: the learner retries and keeps serving.
  ASSERT_TRUE(replay->Signal(SIGTERM));
  ASSERT_EQ(replay->Wait(absl::Seconds(10)), 0) << Stderr("replay.err");
  replay.reset();
  for (std::string line = learner.ReadLine(absl::Milliseconds(500)); !line.empty();
       line = learner.ReadLine(absl::Milliseconds(500))) {
    last_update = std::max(last_update, ParsePublished(line).second);
  }
  EXPECT_TRUE(learner.Running());
  EXPECT_NE(Stderr("learner.err").find("retrying"), std::string::npos) << Stderr("learner.err");

  // It comes back on the same address, empty, and is fed again: learning goes on.
  replay = std::make_unique<Child>();
  ASSERT_EQ(StartReplay(replay.get(), replay_address), replay_address);
  ASSERT_NO_FATAL_FAILURE(FeedReplay(replay_address));
  int64_t update = -1;
  for (std::string line = learner.ReadLine(absl::Seconds(30)); !line.empty();
       line = learner.ReadLine(absl::Seconds(30))) {
    update = ParsePublished(line).second;
    if (update > last_update) break;
  }
  EXPECT_GT(update, last_update) << Stderr("learner.err");
  EXPECT_NE(Stderr("learner.err").find("sampling again"), std::string::npos);
  ASSERT_TRUE(learner.Signal(SIGTERM));
  EXPECT_EQ(learner.Wait(absl::Seconds(20)), 0) << Stderr("learner.err");
  ASSERT_TRUE(replay->Signal(SIGTERM));
  EXPECT_EQ(replay->Wait(absl::Seconds(10)), 0) << Stderr("replay.err");
}

TEST_F(LearnerServiceTest, RetriesAnUnreachableReplayServiceUntilStopped) {
  // Port 1 on loopback: nothing listens there.
  const std::string config = WriteLearnerConfig("127.0.0.1:1");
  Child learner;
  const auto [address, metrics_address] = StartLearner(&learner, config, "learner.err");
  ASSERT_FALSE(address.empty());
  // The first version is served although no update was made.
  auto client = actor::PolicyClient::Create({.server_address = address, .vehicle_id = "truck-2"});
  ASSERT_TRUE(client.ok());
  auto p = (*client)->FetchLatest();
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->version, 1u);
  EXPECT_FALSE(p->policy.residual_active);  // RPL before the critic has learnt
  absl::SleepFor(absl::Milliseconds(800));
  EXPECT_TRUE(learner.Running());
  EXPECT_NE(Stderr("learner.err").find("retrying"), std::string::npos) << Stderr("learner.err");
  ASSERT_TRUE(learner.Signal(SIGTERM));
  EXPECT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr("learner.err");
  EXPECT_EQ(CheckpointUpdates(out_dir_), 0);
}

TEST_F(LearnerServiceTest, ConfigIsStrictAndErrorsNameTheField) {
  auto run = [&](const std::vector<std::string>& args) {
    Child c;
    std::vector<std::string> argv = {RPL_LEARNER};
    argv.insert(argv.end(), args.begin(), args.end());
    EXPECT_TRUE(c.Spawn(argv, (dir_ / "err.txt").string()));
    const int code = c.Wait(absl::Seconds(10));
    return std::make_pair(code, Stderr("err.txt"));
  };
  // Unknown key: file and line.
  {
    const std::string config = WriteLearnerConfig("127.0.0.1:1", "batch_size: 5\n");
    const auto [code, err] = run({"--config", config});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("learner.yaml:17: unknown key 'batch_size'"), std::string::npos) << err;
  }
  // Missing replay_address.
  {
    const std::string config = WriteLearnerConfig("");
    const auto [code, err] = run({"--config", config});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("replay_address: is required"), std::string::npos) << err;
  }
  // A bad value: file, line and field.
  {
    const std::string config = WriteLearnerConfig("127.0.0.1:1", "", "bad.yaml");
    std::string text = ReadFile(config);
    text.replace(text.find("publish_every_updates: 5"), 24, "publish_every_updates: 0");
    std::ofstream(config) << text;
    const auto [code, err] = run({"--config", config});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("bad.yaml:8: publish_every_updates: 0 has to be >= 1"), std::string::npos)
        << err;
  }
  // A bad section value names the section.
  {
    const std::string config = WriteLearnerConfig("127.0.0.1:1", "", "mpo.yaml");
    std::ofstream(config, std::ios::app) << "  discount: 2\n";
    const auto [code, err] = run({"--config", config});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("mpo.yaml:17: mpo.discount (2) must be in [0, 1]"), std::string::npos)
        << err;
  }
  {
    const auto [code, err] = run({});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("--config"), std::string::npos) << err;
  }
  {
    const auto [code, err] = run({"--config", (dir_ / "missing.yaml").string()});
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("missing.yaml"), std::string::npos) << err;
  }
  {
    const auto [code, err] = run({"--help"});
    EXPECT_EQ(code, 0);
  }
}

TEST_F(LearnerServiceTest, CorruptOrMismatchedCheckpointIsAnErrorNamingTheFile) {
  // A real checkpoint first (no replay service: 0 updates).
  const std::string config = WriteLearnerConfig("127.0.0.1:1");
  {
    Child learner;
    ASSERT_FALSE(StartLearner(&learner, config, "learner.err").first.empty());
    ASSERT_TRUE(learner.Signal(SIGTERM));
    ASSERT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr("learner.err");
  }
  const fs::path ckpt = out_dir_ / "checkpoint";
  const std::string networks = ReadFile((ckpt / "networks.rplw").string());
  const std::string state = ReadFile((ckpt / "learner_state.bin").string());
  ASSERT_FALSE(networks.empty());
  ASSERT_FALSE(state.empty());
  auto run = [&](const std::string& cfg) {
    Child c;
    EXPECT_TRUE(c.Spawn({RPL_LEARNER, "--config", cfg}, (dir_ / "err.txt").string()));
    const std::string first = c.ReadLine(absl::Seconds(10));
    const int code = c.Wait(absl::Seconds(10));
    EXPECT_EQ(first, "");  // never served
    return std::make_pair(code, Stderr("err.txt"));
  };
  {
    std::ofstream(ckpt / "networks.rplw", std::ios::trunc) << "not a weight file";
    const auto [code, err] = run(config);
    EXPECT_EQ(code, 1);
    EXPECT_NE(err.find("networks.rplw"), std::string::npos) << err;
    std::ofstream(ckpt / "networks.rplw", std::ios::trunc | std::ios::binary) << networks;
  }
  {
    std::string flipped = state;
    flipped[flipped.size() / 2] ^= 0x5a;
    std::ofstream(ckpt / "learner_state.bin", std::ios::trunc | std::ios::binary) << flipped;
    const auto [code, err] = run(config);
    EXPECT_EQ(code, 1);
    EXPECT_NE(err.find("learner_state.bin"), std::string::npos) << err;
    EXPECT_NE(err.find("corrupt"), std::string::npos) << err;
    std::ofstream(ckpt / "learner_state.bin", std::ios::trunc | std::ios::binary) << state;
  }
  {
    std::ofstream(ckpt / "learner_service_state.txt", std::ios::app) << "garbage 1\n";
    const auto [code, err] = run(config);
    EXPECT_EQ(code, 1);
    EXPECT_NE(err.find("learner_service_state.txt"), std::string::npos) << err;
  }
  {
    fs::remove(ckpt / "learner_service_state.txt");
    const auto [code, err] = run(config);
    EXPECT_EQ(code, 1);
    EXPECT_NE(err.find("learner_service_state.txt: missing"), std::string::npos) << err;
  }
  {
    // Another architecture than the checkpoint's.
    fs::remove_all(ckpt);
    {
      Child learner;
      ASSERT_FALSE(StartLearner(&learner, config, "learner.err").first.empty());
      ASSERT_TRUE(learner.Signal(SIGTERM));
      ASSERT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr("learner.err");
    }
    std::string text = ReadFile(config);
    text.replace(text.find("[32, 32]"), 8, "[16]");
    const fs::path other = dir_ / "other.yaml";
    std::ofstream(other) << text;
    const auto [code, err] = run(other.string());
    EXPECT_EQ(code, 1);
    EXPECT_NE(err.find("cannot restore the checkpoint"), std::string::npos) << err;
  }
}

TEST_F(LearnerServiceTest, SignsWhatItPublishesAndHoldsARollbackAcrossARestart) {
  auto key = WriteNewKeyPair((dir_ / "keys").string());
  ASSERT_TRUE(key.ok()) << key.status();
  const std::string key_path = (dir_ / "keys" / kPrivateKeyFileName).string();
  auto trust = std::make_shared<actor::PolicyTrust>();
  trust->keys.Add(key->public_key());
  trust->require_signed = true;
  // No replay service: the learner publishes its first version and retries.
  const std::string config =
      WriteLearnerConfig("127.0.0.1:1", "signing_key_path: " + key_path + "\n");
  const std::string store_dir = (out_dir_ / "policy_versions").string();
  {
    Child learner;
    const auto [address, metrics_address] = StartLearner(&learner, config, "learner.err");
    ASSERT_FALSE(address.empty());
    auto client = *actor::PolicyClient::Create(
        {.server_address = address, .vehicle_id = "truck-1", .trust = trust});
    auto p = client->FetchLatest();
    ASSERT_TRUE(p.ok()) << p.status();
    EXPECT_EQ(p->version, 1u);
    EXPECT_TRUE(p->signature_verified);
    EXPECT_EQ(p->signing_key_id, key->key_id());
    EXPECT_NE(Stderr("learner.err").find("signing published versions with key " + key->key_id()),
              std::string::npos);
    // The running learner holds its store: nobody else can publish into it.
    auto busy = learner::PolicyStore::Open({.directory = store_dir});
    EXPECT_TRUE(absl::IsFailedPrecondition(busy.status())) << busy.status();
    ASSERT_TRUE(learner.Signal(SIGTERM));
    EXPECT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr("learner.err");
  }
  // The learner stopped: a rollback to version 1 (as `rpl policy rollback` makes it).
  {
    auto store = learner::PolicyStore::Open(
        {.directory = store_dir, .signing_key = std::make_shared<const SigningKey>(*key)});
    ASSERT_TRUE(store.ok()) << store.status();
    EXPECT_TRUE((*store)->load_errors().empty());
    auto r = (*store)->PublishRollback(1);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ((*r)->version, 2u);
  }
  // Restarted, the learner serves the rollback instead of publishing over it.
  {
    Child learner;
    const auto [address, metrics_address] = StartLearner(&learner, config, "learner2.err");
    ASSERT_FALSE(address.empty());
    auto client = *actor::PolicyClient::Create(
        {.server_address = address, .vehicle_id = "truck-1", .trust = trust});
    auto p = client->FetchLatest();
    ASSERT_TRUE(p.ok()) << p.status();
    EXPECT_EQ(p->version, 2u);
    EXPECT_TRUE(p->rollback);
    EXPECT_EQ(p->rollback_to_version, 1u);
    EXPECT_TRUE(p->signature_verified);
    EXPECT_NE(Stderr("learner2.err").find("holding rollback version 2"), std::string::npos)
        << Stderr("learner2.err");
    ASSERT_TRUE(learner.Signal(SIGTERM));
    EXPECT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr("learner2.err");
  }
  // A key file that is not there is an error naming it.
  const std::string missing = (dir_ / "nope.pem").string();
  const std::string bad =
      WriteLearnerConfig("127.0.0.1:1", "signing_key_path: " + missing + "\n", "bad.yaml");
  Child learner;
  ASSERT_TRUE(learner.Spawn({RPL_LEARNER, "--config", bad}, (dir_ / "bad.err").string()));
  EXPECT_NE(learner.Wait(absl::Seconds(20)), 0);
  EXPECT_NE(Stderr("bad.err").find(missing), std::string::npos) << Stderr("bad.err");
}

// A checkpoint is written into checkpoint.next and swapped in (common/atomic_dir.h). Whatever
// instant a SIGKILL hit, out_dir holds one of the layouts below; each is built here by hand from
// two real checkpoints (of updates 10 and 20), and the restarted learner must restore the complete
// checkpoint of that instant, log and remove the leftover, serve, and exit 0 on SIGTERM.
TEST_F(LearnerServiceTest, RestartsFromACompleteCheckpointWhereverACrashInterruptedOne) {
  const fs::path sets = dir_ / "sets";
  {
    Child replay;
    const std::string replay_address = StartReplay(&replay);
    ASSERT_FALSE(replay_address.empty());
    ASSERT_NO_FATAL_FAILURE(FeedReplay(replay_address));
    for (int updates : {10, 20}) {
      std::string text = ReadFile(WriteLearnerConfig(replay_address));
      text.replace(text.find("max_updates: 0"), 14, "max_updates: " + std::to_string(updates));
      const fs::path bounded = dir_ / "bounded.yaml";
      std::ofstream(bounded) << text;
      Child learner;
      ASSERT_FALSE(StartLearner(&learner, bounded.string(), "make.err").first.empty());
      ASSERT_EQ(learner.Wait(absl::Seconds(60)), 0) << Stderr("make.err");
      ASSERT_EQ(CheckpointUpdates(out_dir_), updates);
      EXPECT_FALSE(fs::exists(out_dir_ / "checkpoint.next"));
      fs::create_directories(sets);
      fs::copy(out_dir_ / "checkpoint", sets / std::to_string(updates),
               fs::copy_options::recursive);
    }
    ASSERT_TRUE(replay.Signal(SIGTERM));
    EXPECT_EQ(replay.Wait(absl::Seconds(10)), 0) << Stderr("replay.err");
  }
  const fs::path old_set = sets / "10", new_set = sets / "20";
  // The new set as the crash left it while writing: MpoLearner::Save's files, not the state.
  const fs::path partial = sets / "partial";
  fs::create_directories(partial);
  fs::copy(new_set / "networks.rplw", partial / "networks.rplw");
  fs::copy(new_set / "learner_state.bin", partial / "learner_state.bin");

  struct Layout {
    const char* when;
    std::vector<std::pair<fs::path, std::string>> dirs;  // set -> name in out_dir
    int64_t restored;                                    // -1: no checkpoint, a fresh start
  };
  const std::vector<Layout> layouts = {
      {"staging created", {{old_set, "checkpoint"}, {"", "checkpoint.next"}}, 10},
      {"staging half written", {{old_set, "checkpoint"}, {partial, "checkpoint.next"}}, 10},
      {"staging written and synced", {{old_set, "checkpoint"}, {new_set, "checkpoint.next"}}, 10},
      {"swapped, old set not removed", {{new_set, "checkpoint"}, {old_set, "checkpoint.next"}}, 20},
      {"rename fallback, between the renames",
       {{old_set, "checkpoint.old"}, {new_set, "checkpoint.next"}},
       10},
      {"rename fallback, old set not removed",
       {{new_set, "checkpoint"}, {old_set, "checkpoint.old"}},
       20},
      {"first checkpoint, staging half written", {{partial, "checkpoint.next"}}, -1},
  };
  int n = 0;
  for (const Layout& l : layouts) {
    SCOPED_TRACE(l.when);
    out_dir_ = dir_ / ("case" + std::to_string(++n));
    fs::create_directories(out_dir_);
    for (const auto& [set, name] : l.dirs) {
      if (set.empty()) {
        fs::create_directories(out_dir_ / name);
      } else {
        fs::copy(set, out_dir_ / name, fs::copy_options::recursive);
      }
    }
    const std::string err = "case" + std::to_string(n) + ".err";
    const std::string config = WriteLearnerConfig("127.0.0.1:1", "", "case.yaml");
    Child learner;
    ASSERT_FALSE(StartLearner(&learner, config, err).first.empty()) << Stderr(err);
    const auto [version, update] = ParsePublished(learner.ReadLine(absl::Seconds(5)));
    EXPECT_EQ(version, 1u);
    EXPECT_EQ(update, std::max<int64_t>(l.restored, 0)) << Stderr(err);
    ASSERT_TRUE(learner.Signal(SIGTERM));
    EXPECT_EQ(learner.Wait(absl::Seconds(10)), 0) << Stderr(err);
    const std::string log = Stderr(err);
    EXPECT_NE(log.find("(left by an interrupted replacement)"), std::string::npos) << log;
    if (l.restored >= 0) {
      EXPECT_NE(log.find("at update " + std::to_string(l.restored)), std::string::npos) << log;
    } else {
      EXPECT_EQ(log.find("restored"), std::string::npos) << log;
    }
    EXPECT_FALSE(fs::exists(out_dir_ / "checkpoint.next"));
    EXPECT_FALSE(fs::exists(out_dir_ / "checkpoint.old"));
    // No update without a replay service: the checkpoint is the one restored (a fresh start
    // writes its first, of update 0, on SIGTERM).
    EXPECT_EQ(CheckpointUpdates(out_dir_), std::max<int64_t>(l.restored, 0));
  }
}

}  // namespace
}  // namespace rpl
