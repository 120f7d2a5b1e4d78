#include "replay/experience_log.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

namespace fs = std::filesystem;

LoggedChunk MakeChunk(const std::string& id, uint64_t first, int n) {
  LoggedChunk c;
  c.vehicle_id = id;
  c.episode = 3;
  c.first_step = first;
  c.obs_size = 4;
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < 4; ++k) c.observations.push_back(static_cast<float>(first + i) + 0.25f * k);
    c.action_torque.push_back(0.5f);
    c.action_gear.push_back(i % 3);
    c.reward.push_back(-0.1f * i);
    c.log_prob.push_back(-1.0f);
    c.done.push_back(i == n - 1 ? 1 : 0);
    c.plant_steps.push_back(1);
  }
  return c;
}

class ExperienceLogTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::path(::testing::TempDir()) /
            ("experience_log_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name()))
               .string();
    fs::remove_all(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  std::unique_ptr<ExperienceLog> Open() {
    ExperienceLogOptions o;
    o.dir = dir_;
    auto log = ExperienceLog::Open(o);
    EXPECT_TRUE(log.ok()) << log.status();
    return log.ok() ? std::move(*log) : nullptr;
  }
  // Every record from segment 0 on.
  absl::Status ReadAll(ExperienceLog* log, std::vector<LoggedChunk>* out,
                       LogRecoveryStats* stats) {
    return log->Replay(
        0,
        [&](const LoggedChunk& c) {
          out->push_back(c);
          return absl::OkStatus();
        },
        stats);
  }
  std::vector<fs::path> Segments() const {
    std::vector<fs::path> s;
    for (const auto& e : fs::directory_iterator(dir_)) {
      if (e.path().extension() == ".log") s.push_back(e.path());
    }
    std::sort(s.begin(), s.end());
    return s;
  }
  std::string dir_;
};

TEST(Crc32cTest, MatchesTheStandardCheckValue) {
  EXPECT_EQ(Crc32c("123456789", 9), 0xE3069283u);
}

TEST(LoggedChunkTest, EncodesAndDecodesEveryField) {
  const LoggedChunk c = MakeChunk("truck-1", 40, 5);
  auto d = DecodeLoggedChunk(EncodeLoggedChunk(c));
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->vehicle_id, "truck-1");
  EXPECT_EQ(d->episode, 3u);
  EXPECT_EQ(d->first_step, 40u);
  EXPECT_EQ(d->observations, c.observations);
  EXPECT_EQ(d->action_gear, c.action_gear);
  EXPECT_EQ(d->done, c.done);
  std::string bytes = EncodeLoggedChunk(c);
  EXPECT_EQ(DecodeLoggedChunk(bytes.substr(0, bytes.size() - 1)).status().code(),
            absl::StatusCode::kDataLoss);
}

// Decision intervals: a plant-steps byte per step, flagged in the observation-size byte; a
// chunk of one-step transitions is written as before they existed (old logs read back).
TEST(LoggedChunkTest, DecisionIntervalsRoundTripAndOneStepChunksKeepTheOldFormat) {
  LoggedChunk c = MakeChunk("truck-1", 40, 5);
  const std::string one_step = EncodeLoggedChunk(c);
  const size_t obs_byte = 1 + c.vehicle_id.size() + 8 + 8 + 4;
  EXPECT_EQ(static_cast<uint8_t>(one_step[obs_byte]), 4);
  EXPECT_EQ(one_step.size(), obs_byte + 1 + 5 * (4 * 4 + 4 + 4 + 4 + 4 + 1));
  c.plant_steps = {5, 5, 3, 5, 1};
  const std::string held = EncodeLoggedChunk(c);
  EXPECT_EQ(static_cast<uint8_t>(held[obs_byte]), 0x80 | 4);
  EXPECT_EQ(held.size(), one_step.size() + 5);
  auto d = DecodeLoggedChunk(held);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->obs_size, 4);
  EXPECT_EQ(d->plant_steps, c.plant_steps);
  EXPECT_EQ(d->observations, c.observations);
  EXPECT_EQ(DecodeLoggedChunk(one_step)->plant_steps, std::vector<uint8_t>(5, 1));
  // A plant-steps byte out of range is damage, named.
  std::string bad = held;
  bad[bad.size() - 1] = 0;
  auto refused = DecodeLoggedChunk(bad);
  ASSERT_EQ(refused.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(refused.status().message().find("control steps"), std::string::npos)
      << refused.status();
  d->DropFront(2);
  EXPECT_EQ(d->plant_steps, (std::vector<uint8_t>{3, 5, 1}));
}

TEST_F(ExperienceLogTest, ReplaysRecordsInOrderAcrossReopens) {
  {
    auto log = Open();
    ASSERT_TRUE(log->Append(MakeChunk("a", 0, 3)).ok());
    ASSERT_TRUE(log->Append(MakeChunk("b", 0, 2)).ok());
    EXPECT_FALSE(log->synced());
    EXPECT_TRUE(log->SyncDue(absl::Now()));  // every_chunk: at once
    ASSERT_TRUE(log->Sync().ok());
    EXPECT_TRUE(log->synced());
    EXPECT_EQ(log->records_appended(), 2);
  }
  {
    auto log = Open();
    std::vector<LoggedChunk> got;
    LogRecoveryStats stats;
    ASSERT_TRUE(ReadAll(log.get(), &got, &stats).ok());
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(got[0].vehicle_id, "a");
    EXPECT_EQ(got[1].vehicle_id, "b");
    EXPECT_EQ(stats.torn_tail_bytes, 0);
    // Appends after a reopen go to a new segment.
    ASSERT_TRUE(log->Append(MakeChunk("a", 3, 1)).ok());
  }
  EXPECT_EQ(Segments().size(), 2u);
  auto log = Open();
  std::vector<LoggedChunk> got;
  LogRecoveryStats stats;
  ASSERT_TRUE(ReadAll(log.get(), &got, &stats).ok());
  EXPECT_EQ(got.size(), 3u);
  EXPECT_EQ(stats.segments, 2);
}

TEST_F(ExperienceLogTest, TruncatesATornTailAndCountsIt) {
  {
    auto log = Open();
    ASSERT_TRUE(log->Append(MakeChunk("a", 0, 3)).ok());
    ASSERT_TRUE(log->Append(MakeChunk("a", 3, 3)).ok());
  }
  const fs::path seg = Segments().back();
  const auto full = fs::file_size(seg);
  fs::resize_file(seg, full - 7);  // the second record's last bytes never landed
  auto log = Open();
  std::vector<LoggedChunk> got;
  LogRecoveryStats stats;
  ASSERT_TRUE(ReadAll(log.get(), &got, &stats).ok());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_GT(stats.torn_tail_bytes, 0);
  EXPECT_LT(fs::file_size(seg), full - 7);  // cut back to the end of the first record
  // Read again: clean now.
  got.clear();
  ASSERT_TRUE(ReadAll(log.get(), &got, &stats).ok());
  EXPECT_EQ(got.size(), 1u);
  EXPECT_EQ(stats.torn_tail_bytes, 0);
}

TEST_F(ExperienceLogTest, RefusesCorruptionInTheMiddleNamingFileAndOffsetAndKeepsTheFile) {
  {
    auto log = Open();
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(log->Append(MakeChunk("a", 3 * i, 3)).ok());
  }
  const fs::path seg = Segments().back();
  const auto size = fs::file_size(seg);
  const size_t record = size / 3;
  {
    std::fstream f(seg, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(record + 20));  // inside the second record's payload
    f.put('\x55');
  }
  auto log = Open();
  std::vector<LoggedChunk> got;
  LogRecoveryStats stats;
  absl::Status s = ReadAll(log.get(), &got, &stats);
  EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss) << s;
  EXPECT_NE(s.message().find(seg.string()), std::string::npos) << s;
  EXPECT_NE(s.message().find("offset " + std::to_string(record)), std::string::npos) << s;
  EXPECT_EQ(fs::file_size(seg), size);  // nothing deleted
}

TEST_F(ExperienceLogTest, CorruptionInAnEarlierSegmentIsNeverTakenForATornTail) {
  {
    auto log = Open();
    ASSERT_TRUE(log->Append(MakeChunk("a", 0, 3)).ok());
  }
  {
    auto log = Open();
    ASSERT_TRUE(log->Append(MakeChunk("a", 3, 3)).ok());
  }
  const fs::path first = Segments().front();
  fs::resize_file(first, fs::file_size(first) - 3);
  auto log = Open();
  std::vector<LoggedChunk> got;
  LogRecoveryStats stats;
  absl::Status s = ReadAll(log.get(), &got, &stats);
  EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss) << s;
  EXPECT_NE(s.message().find(first.string() + ": offset 0"), std::string::npos) << s;
}

TEST_F(ExperienceLogTest, RotateAndRemoveBeforeCompactCoveredSegments) {
  auto log = Open();
  ASSERT_TRUE(log->Append(MakeChunk("a", 0, 3)).ok());
  auto n = log->Rotate();
  ASSERT_TRUE(n.ok());
  ASSERT_TRUE(log->Append(MakeChunk("a", 3, 3)).ok());
  const SnapshotFiles snap = log->SnapshotPaths(*n);
  std::ofstream(snap.table_path) << "t";
  EXPECT_FALSE(log->LatestSnapshot().has_value());  // the .ingest file is missing
  std::ofstream(snap.ingest_path) << "i";
  ASSERT_TRUE(log->LatestSnapshot().has_value());
  EXPECT_EQ(log->LatestSnapshot()->number, *n);
  ASSERT_TRUE(log->RemoveBefore(*n).ok());
  ASSERT_EQ(Segments().size(), 1u);
  std::vector<LoggedChunk> got;
  LogRecoveryStats stats;
  ASSERT_TRUE(log->Replay(*n, [&](const LoggedChunk& c) {
                    got.push_back(c);
                    return absl::OkStatus();
                  }, &stats)
                  .ok());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].first_step, 3u);
}

TEST_F(ExperienceLogTest, IntervalPolicySyncsWhenDue) {
  ExperienceLogOptions o;
  o.dir = dir_;
  o.fsync = FsyncPolicy::kInterval;
  o.fsync_interval = absl::Milliseconds(20);
  auto log = ExperienceLog::Open(o);
  ASSERT_TRUE(log.ok());
  ASSERT_TRUE((*log)->Append(MakeChunk("a", 0, 3)).ok());
  EXPECT_FALSE((*log)->synced());
  EXPECT_FALSE((*log)->SyncDue(absl::Now()));
  EXPECT_TRUE((*log)->SyncDue(absl::Now() + absl::Milliseconds(25)));
  ASSERT_TRUE((*log)->Sync().ok());
  EXPECT_TRUE((*log)->synced());
  o.fsync_interval = absl::ZeroDuration();
  EXPECT_EQ(ExperienceLog::Open(o).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rpl::replay
