// The replay service end to end: the DDS ingest, the table, the gRPC ReplayService and
// ReplayClient in one process, and the rpl-replay binary as a real process (checkpoint on
// SIGTERM, restore on start, bad configs). Real Cyclone DDS on loopback (this process's own
// CYCLONEDDS_URI file and per-test domain ids), real gRPC servers on 127.0.0.1:0.
#include "replay/replay_service.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/time/clock.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "actor/experience_writer.h"
#include "gtest/gtest.h"
#include "replay/dds_ingest.h"
#include "replay/replay_client.h"
#include "replay/step_layout.h"
#include "replay/table.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using actor::ExperienceStepRecord;
using actor::ExperienceWriter;
using actor::ExperienceWriterOptions;
using replay::ReplayBatch;
using replay::ReplayClient;
using replay::ReplayServer;

// rpl-replay's default state: the RPL agent's eco_assist observation.
constexpr int kObsSize = 9;
constexpr int kWidth = kObsSize + 5;
constexpr int kLength = 4;
constexpr int kStepsPerVehicle = 20;
// Sequences of kLength share one step: starts 0, 3, ..., 15 of 20 steps.
constexpr int kSequencesPerVehicle = 6;
constexpr double kDiscount = 0.97;

ExperienceStepRecord MakeStep(int v, int t) {
  ExperienceStepRecord s;
  for (int k = 0; k < kObsSize; ++k) s.observation.push_back(v * 1000.0f + t + 0.125f * k);
  s.source_torque_nm = 1000.0f + t;
  s.applied_torque_nm = 1100.0f + t;
  s.action_torque = 0.01f * t;
  s.action_gear = t % 3;
  s.log_prob = -0.5f - 0.001f * t;
  s.reward = -0.001f * t;
  s.reward_terms = {0.1f, 0.2f, 0.3f, 0.4f, 0.5f};
  return s;
}

std::vector<float> ExpectedRow(const ExperienceStepRecord& s) {
  replay::StepLayout layout{kObsSize};
  std::vector<float> row(layout.width());
  replay::EncodeStep(layout, s.observation.data(), s.action_torque, s.action_gear, s.reward,
                     kDiscount, s.log_prob, row.data());
  return row;
}

std::string VehicleId(int v) { return "truck-" + std::to_string(v); }

class ReplayServiceTest : public testing_dds::DdsFilesTest {
 protected:
  void SetUp() override {
    SetUpDdsFiles("replay_service");
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Publishes kStepsPerVehicle steps of vehicles 1 and 2 (interleaved) and waits for acks;
  // fills rows_ with the rows the ingest has to store.
  void Publish() {
    ExperienceWriterOptions wo;
    wo.domain_id = domain_id_;
    wo.topic = topic_;
    wo.chunk_steps = 5;
    wo.match_timeout = absl::Seconds(5);
    auto writer = ExperienceWriter::Create(wo);
    ASSERT_TRUE(writer.ok()) << writer.status();
    for (int t = 0; t < kStepsPerVehicle; ++t) {
      for (int v = 1; v <= 2; ++v) {
        const ExperienceStepRecord s = MakeStep(v, t);
        ASSERT_TRUE((*writer)->Add(VehicleId(v), 0, 1, s).ok());
        rows_[VehicleId(v)].push_back(ExpectedRow(s));
      }
    }
    ASSERT_TRUE((*writer)->Flush().ok());
    ASSERT_TRUE((*writer)->WaitForAcks(absl::Seconds(5)).ok());
    chunks_written_ += (*writer)->chunks_written();
  }

  // Every sequence of `b` equals kLength consecutive rows that vehicle `source` wrote.
  void ExpectWrittenRows(const ReplayBatch& b) {
    ASSERT_EQ(b.length, kLength);
    ASSERT_EQ(b.width, kWidth);
    ASSERT_EQ(b.data.size(), static_cast<size_t>(b.num_sequences * kLength * kWidth));
    for (int i = 0; i < b.num_sequences; ++i) {
      const auto it = rows_.find(b.sources[i]);
      ASSERT_NE(it, rows_.end()) << b.sources[i];
      const std::vector<float> got(b.data.begin() + i * kLength * kWidth,
                                   b.data.begin() + (i + 1) * kLength * kWidth);
      bool found = false;
      for (size_t t0 = 0; t0 + kLength <= it->second.size() && !found; ++t0) {
        std::vector<float> want;
        for (int t = 0; t < kLength; ++t) {
          want.insert(want.end(), it->second[t0 + t].begin(), it->second[t0 + t].end());
        }
        found = want == got;
      }
      EXPECT_TRUE(found) << "sequence " << i << " (key " << b.keys[i] << ", " << b.sources[i]
                         << ") matches no rows written";
    }
  }

  std::map<std::string, std::vector<std::vector<float>>> rows_;
  int64_t chunks_written_ = 0;
};

TEST_F(ReplayServiceTest, InProcessIngestServerAndClient) {
  replay::TableOptions topt;
  topt.max_size = 1000;
  topt.spec = {kLength, kWidth};
  auto table = replay::Table::Create(topt);
  ASSERT_TRUE(table.ok()) << table.status();
  replay::IngestOptions io;
  io.domain_id = domain_id_;
  io.topic = topic_;
  io.obs_size = kObsSize;
  io.sequence_length = kLength;
  io.discount = kDiscount;
  auto ingest = replay::ExperienceIngest::Create(io, table->get());
  ASSERT_TRUE(ingest.ok()) << ingest.status();
  auto server = ReplayServer::Start(table->get(), ingest->get(), {});
  ASSERT_TRUE(server.ok()) << server.status();
  ASSERT_GT((*server)->port(), 0);

  Publish();
  ASSERT_TRUE((*ingest)->WaitForChunks(chunks_written_, absl::Seconds(5)));
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while ((*table)->size() < 2 * kSequencesPerVehicle && absl::Now() < deadline) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  ASSERT_EQ((*table)->size(), 2 * kSequencesPerVehicle);

  auto client = ReplayClient::Create({.server_address = (*server)->address()});
  ASSERT_TRUE(client.ok());
  ASSERT_TRUE((*client)->StartSampling(3 * kLength, kLength, kWidth, 3).ok());
  for (int i = 0; i < 3; ++i) {
    auto b = (*client)->Next();
    ASSERT_TRUE(b.ok()) << b.status();
    ASSERT_EQ(b->num_sequences, 3);
    ExpectWrittenRows(*b);
  }
  EXPECT_TRUE(absl::IsOutOfRange((*client)->Next().status()));

  auto info = (*client)->GetInfo();
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->size(), 2 * kSequencesPerVehicle);
  EXPECT_EQ(info->inserts(), 2 * kSequencesPerVehicle);
  EXPECT_EQ(info->samples(), 9);
  EXPECT_EQ(info->evictions(), 0);
  EXPECT_EQ(info->sequence_length(), kLength);
  EXPECT_EQ(info->sequence_width(), kWidth);
  EXPECT_EQ(info->rate_limiter().min_size_to_sample(), 1);
  EXPECT_FALSE(info->closed());
  ASSERT_TRUE(info->has_ingest());
  EXPECT_EQ(info->ingest().chunks_received(), chunks_written_);
  EXPECT_EQ(info->ingest().chunks_accepted(), chunks_written_);
  EXPECT_EQ(info->ingest().chunks_rejected(), 0);
  EXPECT_EQ(info->ingest().rejected_by_reason_size(), replay::kNumRejectReasons);
  EXPECT_EQ(info->ingest().steps_accepted(), 2 * kStepsPerVehicle);
  EXPECT_EQ(info->ingest().sequences_inserted(), 2 * kSequencesPerVehicle);
  EXPECT_EQ(info->ingest().gaps(), 0);
  EXPECT_EQ(info->ingest().duplicate_chunks(), 0);
  EXPECT_EQ(info->ingest().vehicles(), 2);

  // A request that does not match the table names the field.
  ASSERT_TRUE((*client)->StartSampling(10, 5).ok());
  auto bad = (*client)->Next();
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status())) << bad.status();
  EXPECT_NE(bad.status().message().find("sequence_length"), std::string::npos) << bad.status();
  ASSERT_TRUE((*client)->StartSampling(kLength, kLength, kWidth + 1).ok());
  bad = (*client)->Next();
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status())) << bad.status();
  EXPECT_NE(bad.status().message().find("sequence_width"), std::string::npos) << bad.status();
  ASSERT_TRUE((*client)->StartSampling(kLength + 1, kLength).ok());
  bad = (*client)->Next();
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status())) << bad.status();
  EXPECT_NE(bad.status().message().find("batch_size_transitions"), std::string::npos);
  // Found by fuzz/replay_requests_fuzz.cc (fuzz/corpus/replay_requests/regression_huge_batch):
  // 2^20 sequences per batch made the server build a batch of hundreds of MiB (the client saw
  // RESOURCE_EXHAUSTED only after that). Now the request is refused before anything is drawn.
  ASSERT_TRUE((*client)->StartSampling(kLength << 20, kLength).ok());
  bad = (*client)->Next();
  EXPECT_TRUE(absl::IsInvalidArgument(bad.status())) << bad.status();
  EXPECT_NE(bad.status().message().find("floats per batch"), std::string::npos) << bad.status();
  EXPECT_NE(bad.status().message().find("at most 16777216"), std::string::npos) << bad.status();

  (*server)->Shutdown();
  (*ingest)->Stop();
}

TEST_F(ReplayServiceTest, StreamBlockedByRateLimiterEndsAtShutdown) {
  replay::TableOptions topt;
  topt.max_size = 100;
  topt.spec = {kLength, kWidth};
  topt.rate_limiter.min_size_to_sample = 50;  // never reached: Sample waits
  auto table = replay::Table::Create(topt);
  ASSERT_TRUE(table.ok());
  auto server = ReplayServer::Start(table->get(), nullptr, {});
  ASSERT_TRUE(server.ok()) << server.status();
  auto client = ReplayClient::Create({.server_address = (*server)->address()});
  ASSERT_TRUE(client.ok());
  auto info = (*client)->GetInfo();
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_FALSE(info->has_ingest());
  ASSERT_TRUE((*client)->StartSampling(kLength, kLength).ok());
  std::thread stopper([&] {
    absl::SleepFor(absl::Milliseconds(300));
    (*server)->Shutdown();
  });
  const absl::Time start = absl::Now();
  auto b = (*client)->Next();
  stopper.join();
  EXPECT_TRUE(absl::IsUnavailable(b.status())) << b.status();
  EXPECT_LT(absl::Now() - start, absl::Seconds(3));
}

using testing_process::Child;

std::string ReadFile(const fs::path& p) { return testing_process::ReadFile(p.string()); }

class ReplayBinaryTest : public ReplayServiceTest {
 protected:
  std::string WriteConfig(const std::string& extra) {
    const fs::path p = dir_ / "replay.yaml";
    std::ofstream(p) << "listen_address: 127.0.0.1:0\n"
                     << "dds:\n  domain_id: " << domain_id_ << "\n  topic: " << topic_ << "\n"
                     << "agent: rpl\nsequence_length: " << kLength << "\ndiscount: " << kDiscount
                     << "\ntable:\n  max_size: 1000\n"
                     << "checkpoint:\n  path: " << (dir_ / "table.ckpt").string()
                     << "\n  period_s: 60\n"
                     << extra;
    return p.string();
  }

  // Starts rpl-replay and returns the address it printed.
  std::string Start(Child* child, const std::string& config) {
    child->Spawn({RPL_REPLAY, "--config", config}, (dir_ / "stderr.txt").string());
    const std::string line = child->ReadLine(absl::Seconds(5));
    const std::string prefix = "listening on ";
    EXPECT_EQ(line.rfind(prefix, 0), 0u)
        << "stdout: '" << line << "', stderr: " << ReadFile(dir_ / "stderr.txt");
    return line.size() > prefix.size() ? line.substr(prefix.size()) : "";
  }
};

TEST_F(ReplayBinaryTest, ServesCheckpointsOnSigtermAndRestores) {
  const std::string config = WriteConfig("");
  int64_t held = 0;
  {
    Child child;
    const std::string address = Start(&child, config);
    ASSERT_NE(address.find("127.0.0.1:"), std::string::npos);
    Publish();
    auto client = ReplayClient::Create({.server_address = address});
    ASSERT_TRUE(client.ok());
    const absl::Time deadline = absl::Now() + absl::Seconds(5);
    absl::StatusOr<rpl::v1::ReplayInfo> info;
    do {
      info = (*client)->GetInfo();
      ASSERT_TRUE(info.ok()) << info.status();
      if (info->ingest().chunks_received() >= chunks_written_ &&
          info->size() == 2 * kSequencesPerVehicle) {
        break;
      }
      absl::SleepFor(absl::Milliseconds(20));
    } while (absl::Now() < deadline);
    ASSERT_EQ(info->size(), 2 * kSequencesPerVehicle);
    held = info->size();
    ASSERT_TRUE((*client)->StartSampling(2 * kLength, kLength, kWidth, 2).ok());
    for (int i = 0; i < 2; ++i) {
      auto b = (*client)->Next();
      ASSERT_TRUE(b.ok()) << b.status();
      ExpectWrittenRows(*b);
    }
    EXPECT_TRUE(absl::IsOutOfRange((*client)->Next().status()));
    ASSERT_TRUE(child.Signal(SIGTERM));
    EXPECT_EQ(child.Wait(absl::Seconds(5)), 0) << ReadFile(dir_ / "stderr.txt");
    EXPECT_TRUE(fs::exists(dir_ / "table.ckpt"));
  }
  {
    Child child;
    const std::string address = Start(&child, config);
    auto client = ReplayClient::Create({.server_address = address});
    ASSERT_TRUE(client.ok());
    auto info = (*client)->GetInfo();
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_EQ(info->size(), held);
    EXPECT_EQ(info->inserts(), held);
    EXPECT_EQ(info->samples(), 4);
    ASSERT_TRUE(child.Signal(SIGINT));
    EXPECT_EQ(child.Wait(absl::Seconds(5)), 0) << ReadFile(dir_ / "stderr.txt");
  }
}

// With a durability dir, a SIGKILL loses nothing: the restart recovers every sequence from the
// write-ahead log (no snapshot was ever written). A corrupt record inside the log stops the
// next start with exit 1 naming the file and the offset, and deletes nothing.
TEST_F(ReplayBinaryTest, DurabilityDirSurvivesSigkillAndRefusesACorruptLog) {
  const fs::path data = dir_ / "data";
  const std::string config = WriteConfig(
      absl::StrCat("durability:\n  dir: ", data.string(), "\n  fsync: every_chunk\n"));
  {
    Child child;
    const std::string address = Start(&child, config);
    ASSERT_NE(address, "");
    Publish();
    auto client = ReplayClient::Create({.server_address = address});
    ASSERT_TRUE(client.ok());
    const absl::Time deadline = absl::Now() + absl::Seconds(5);
    absl::StatusOr<rpl::v1::ReplayInfo> info;
    do {
      info = (*client)->GetInfo();
      ASSERT_TRUE(info.ok()) << info.status();
      if (info->size() == 2 * kSequencesPerVehicle) break;
      absl::SleepFor(absl::Milliseconds(20));
    } while (absl::Now() < deadline);
    ASSERT_EQ(info->size(), 2 * kSequencesPerVehicle);
    child.Kill();  // SIGKILL: no checkpoint, no snapshot
  }
  ASSERT_FALSE(fs::exists(dir_ / "table.ckpt"));
  std::vector<fs::path> segments;
  for (const auto& e : fs::directory_iterator(data)) {
    if (e.path().extension() == ".log") segments.push_back(e.path());
  }
  ASSERT_EQ(segments.size(), 1u);
  {
    Child child;
    const std::string address = Start(&child, config);
    ASSERT_NE(address, "");
    auto client = ReplayClient::Create({.server_address = address});
    ASSERT_TRUE(client.ok());
    auto info = (*client)->GetInfo();
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_EQ(info->size(), 2 * kSequencesPerVehicle) << ReadFile(dir_ / "stderr.txt");
    EXPECT_NE(ReadFile(dir_ / "stderr.txt").find("recovered 2 vehicles"), std::string::npos)
        << ReadFile(dir_ / "stderr.txt");
    child.Kill();
  }
  // Corrupt the first record's payload; more records follow it, so this is not a torn tail.
  const auto size = fs::file_size(segments[0]);
  {
    std::fstream f(segments[0], std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(20);
    f.put('\x7f');
  }
  Child child;
  child.Spawn({RPL_REPLAY, "--config", config}, (dir_ / "stderr.txt").string());
  EXPECT_EQ(child.Wait(absl::Seconds(10)), 1);
  const std::string err = ReadFile(dir_ / "stderr.txt");
  EXPECT_NE(err.find(segments[0].string() + ": offset 0: record checksum mismatch"),
            std::string::npos)
      << err;
  EXPECT_EQ(fs::file_size(segments[0]), size);

  const std::string bad = WriteConfig("durability:\n  dir: x\n  fsync: sometimes\n");
  Child child2;
  child2.Spawn({RPL_REPLAY, "--config", bad}, (dir_ / "stderr.txt").string());
  EXPECT_EQ(child2.Wait(absl::Seconds(5)), 2);
  EXPECT_NE(ReadFile(dir_ / "stderr.txt").find("durability.fsync"), std::string::npos)
      << ReadFile(dir_ / "stderr.txt");
}

TEST_F(ReplayBinaryTest, BadConfigExitsTwoNamingTheField) {
  const std::string config = WriteConfig("rate_limiter:\n  min_size_to_sample: 0\n");
  Child child;
  child.Spawn({RPL_REPLAY, "--config", config}, (dir_ / "stderr.txt").string());
  EXPECT_EQ(child.Wait(absl::Seconds(5)), 2);
  const std::string err = ReadFile(dir_ / "stderr.txt");
  EXPECT_NE(err.find("replay.yaml:14: rate_limiter.min_size_to_sample"), std::string::npos) << err;

  const std::string unknown = WriteConfig("table_size: 5\n");
  Child child2;
  child2.Spawn({RPL_REPLAY, "--config", unknown}, (dir_ / "stderr.txt").string());
  EXPECT_EQ(child2.Wait(absl::Seconds(5)), 2);
  EXPECT_NE(ReadFile(dir_ / "stderr.txt").find("table_size"), std::string::npos);

  Child child3;
  child3.Spawn({RPL_REPLAY}, (dir_ / "stderr.txt").string());
  EXPECT_EQ(child3.Wait(absl::Seconds(5)), 2);
  EXPECT_NE(ReadFile(dir_ / "stderr.txt").find("--config"), std::string::npos);
}

}  // namespace
}  // namespace rpl
