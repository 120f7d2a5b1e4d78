// The experience stream end to end over real Cyclone DDS on loopback: actor/'s
// ExperienceWriter publishes, replay/'s ExperienceIngest validates, accounts and inserts into a
// replay::Table. Each test uses its own DDS domain id and topic, so parallel tests never meet.
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include "absl/time/time.h"
#include "actor/experience_writer.h"
#include "gtest/gtest.h"
#include "replay/dds_ingest.h"
#include "replay/step_layout.h"
#include "replay/table.h"
#include "tests/dds_test_util.h"

namespace rpl {
namespace {

using actor::ExperienceChunkRecord;
using actor::ExperienceStepRecord;
using actor::ExperienceWriter;
using actor::ExperienceWriterOptions;
using replay::ExperienceIngest;
using replay::IngestOptions;
using replay::RejectReason;

constexpr int kObsSize = 6;

// A recognisable, valid step: vehicle v, step number t of the vehicle.
ExperienceStepRecord MakeStep(int v, int t, bool done) {
  ExperienceStepRecord s;
  for (int k = 0; k < kObsSize; ++k) s.observation.push_back(v * 1000.0f + t + 0.125f * k);
  s.source_torque_nm = 1000.0f + t;
  s.source_gear_change = (t % 3) - 1;
  s.applied_torque_nm = 1100.0f + t;
  s.applied_gear_change = ((t + 1) % 3) - 1;
  s.action_torque = 0.01f * t;
  s.action_gear = t % 3;
  s.log_prob = -0.5f - 0.001f * t;
  s.reward = -0.001f * t;
  s.reward_terms = {0.1f, 0.2f, 0.3f, 0.4f, 0.5f};
  s.done = done;
  return s;
}

// The row the ingest has to store for `s` (the same encoding as the training loop).
std::vector<float> ExpectedRow(const ExperienceStepRecord& s, double discount) {
  replay::StepLayout layout{kObsSize};
  std::vector<float> row(layout.width());
  if (s.done) {
    replay::EncodeFinalStep(layout, s.observation.data(), discount, row.data());
  } else {
    replay::EncodeStep(layout, s.observation.data(), s.action_torque, s.action_gear, s.reward,
                       std::pow(discount, s.plant_steps), s.log_prob, row.data());
  }
  return row;
}

class DdsExperienceTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    config_path_ = new std::string(testing_dds::UseLoopbackDdsConfig("rpl_cyclonedds"));
  }
  static void TearDownTestSuite() {
    std::filesystem::remove(*config_path_);
    delete config_path_;
    config_path_ = nullptr;
  }

  void SetUp() override {
    domain_id_ = testing_dds::DomainIdForCurrentTest("");
    topic_ = "rpl_experience_test_" + std::to_string(getpid());
  }

  void Start(int sequence_length, int chunk_steps) {
    replay::TableOptions topt;
    topt.max_size = 10000;
    topt.spec = {sequence_length, kObsSize + 5};
    topt.seed = 7;
    IngestOptions io;
    io.obs_size = kObsSize;
    io.sequence_length = sequence_length;
    io.discount = discount_;
    ExperienceWriterOptions wo;
    wo.chunk_steps = chunk_steps;
    wo.match_timeout = absl::Seconds(5);
    StartWith(topt, io, wo);
  }

  // The table, the ingest and the writer from these options, on this test's domain and topic.
  void StartWith(const replay::TableOptions& topt, IngestOptions io, ExperienceWriterOptions wo) {
    auto table = replay::Table::Create(topt);
    ASSERT_TRUE(table.ok()) << table.status();
    table_ = std::move(*table);
    io.domain_id = domain_id_;
    io.topic = topic_;
    auto ingest = ExperienceIngest::Create(io, table_.get());
    ASSERT_TRUE(ingest.ok()) << ingest.status();
    ingest_ = std::move(*ingest);
    wo.domain_id = domain_id_;
    wo.topic = topic_;
    auto writer = ExperienceWriter::Create(wo);
    ASSERT_TRUE(writer.ok()) << writer.status();
    writer_ = std::move(*writer);
  }

  // Waits until the ingest has taken every chunk written so far.
  void Drain() {
    ASSERT_TRUE(writer_->WaitForAcks(absl::Seconds(5)).ok());
    ASSERT_TRUE(ingest_->WaitForChunks(writer_->chunks_written(), absl::Seconds(5)))
        << "received " << ingest_->counters().chunks_received << " of "
        << writer_->chunks_written();
  }

  void TearDown() override {
    writer_.reset();
    if (ingest_) ingest_->Stop();
    ingest_.reset();
  }

  static std::string* config_path_;  // the CYCLONEDDS_URI file of this process
  int domain_id_ = 0;
  std::string topic_;
  double discount_ = 0.97;
  std::unique_ptr<replay::Table> table_;
  std::unique_ptr<ExperienceIngest> ingest_;
  std::unique_ptr<ExperienceWriter> writer_;
};

std::string* DdsExperienceTest::config_path_ = nullptr;

TEST_F(DdsExperienceTest, EveryStepOfThreeVehiclesArrivesOnceAndFillsTheTable) {
  constexpr int kLength = 16, kSteps = 100, kEpisodeEnd = 59;  // steps 0..59, then 60..99
  Start(kLength, /*chunk_steps=*/7);
  const std::vector<std::string> ids = {"truck-0", "truck-1", "truck-2"};
  // What each vehicle wrote: its rows per episode.
  std::map<std::string, std::vector<std::vector<std::vector<float>>>> episodes;
  for (int t = 0; t < kSteps; ++t) {
    for (int v = 0; v < 3; ++v) {
      const bool done = t == kEpisodeEnd || t == kSteps - 1;
      const uint64_t episode = t <= kEpisodeEnd ? 0 : 1;
      ExperienceStepRecord s = MakeStep(v, t, done);
      // truck-2 reports decision intervals of 1..5 control steps: discounted to the power k.
      if (v == 2 && !done) s.plant_steps = 1 + t % 5;
      ASSERT_TRUE(writer_->Add(ids[v], episode, /*policy_version=*/3, s).ok());
      auto& eps = episodes[ids[v]];
      if (eps.size() <= episode) eps.emplace_back();
      eps[episode].push_back(ExpectedRow(s, discount_));
    }
  }
  ASSERT_TRUE(writer_->Flush().ok());
  EXPECT_EQ(writer_->next_step("truck-1"), uint64_t{kSteps});
  Drain();

  // Expected sequences: per episode of m rows, rows [15j, 15j + 16) while they fit.
  std::map<std::pair<std::string, float>, std::vector<float>> expected;  // by first obs value
  for (const auto& [id, eps] : episodes) {
    for (const auto& rows : eps) {
      for (size_t start = 0; start + kLength <= rows.size(); start += kLength - 1) {
        std::vector<float> data;
        for (int k = 0; k < kLength; ++k) {
          data.insert(data.end(), rows[start + k].begin(), rows[start + k].end());
        }
        expected[{id, data[0]}] = data;
      }
    }
  }
  ASSERT_EQ(expected.size(), 15u);  // per vehicle: 3 from 60 rows, 2 from 40 rows

  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, 3 * kSteps);
  EXPECT_EQ(c.chunks_rejected, 0);
  EXPECT_EQ(c.missing_steps, 0);
  EXPECT_EQ(c.gaps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
  EXPECT_EQ(c.duplicate_chunks, 0);
  EXPECT_EQ(c.vehicles, 3);
  EXPECT_EQ(c.insert_failures, 0);
  EXPECT_EQ(c.sequences_inserted, static_cast<int64_t>(expected.size()));
  EXPECT_EQ(table_->size(), static_cast<int64_t>(expected.size()));

  // Uniform draws with replacement: 600 draws miss one of 15 sequences with p < 1e-15.
  auto sample = table_->TrySample(600);
  ASSERT_TRUE(sample.ok()) << sample.status();
  std::set<uint64_t> keys;
  for (const replay::Sequence& s : *sample) {
    keys.insert(s.key);
    auto it = expected.find({s.source, s.data[0]});
    ASSERT_NE(it, expected.end()) << s.source << " " << s.data[0];
    EXPECT_EQ(s.data, it->second) << s.source << " from " << s.data[0];
  }
  EXPECT_EQ(keys.size(), expected.size());
}

TEST_F(DdsExperienceTest, RejectsBadChunksByReasonAndKeepsTheVehiclesState) {
  Start(/*sequence_length=*/4, /*chunk_steps=*/8);
  auto chunk = [](const std::string& id, uint64_t first, int n) {
    ExperienceChunkRecord c;
    c.vehicle_id = id;
    c.first_step = first;
    for (int t = 0; t < n; ++t) c.steps.push_back(MakeStep(0, static_cast<int>(first) + t, false));
    return c;
  };
  ExperienceChunkRecord nan_reward = chunk("v", 0, 5);
  nan_reward.steps[2].reward = std::numeric_limits<float>::quiet_NaN();
  ExperienceChunkRecord bad_gear = chunk("v", 0, 5);
  bad_gear.steps[4].action_gear = 3;
  ExperienceChunkRecord short_obs = chunk("v", 0, 5);
  short_obs.steps[1].observation.resize(5);
  ExperienceChunkRecord bad_term = chunk("v", 0, 5);
  bad_term.steps[0].reward_terms[3] = 1.5f;
  ExperienceChunkRecord bad_shift = chunk("v", 0, 5);
  bad_shift.steps[3].applied_gear_change = 2;
  ExperienceChunkRecord inf_obs = chunk("v", 0, 5);
  inf_obs.steps[0].observation[0] = std::numeric_limits<float>::infinity();
  ExperienceChunkRecord no_id = chunk("", 0, 5);
  ExperienceChunkRecord no_interval = chunk("v", 0, 5);
  no_interval.steps[2].plant_steps = 0;
  ExperienceChunkRecord long_done = chunk("v", 0, 5);
  long_done.steps[4].done = true;
  long_done.steps[4].plant_steps = 5;
  for (const auto* c : {&nan_reward, &bad_gear, &short_obs, &bad_term, &bad_shift, &inf_obs, &no_id,
                        &no_interval, &long_done}) {
    ASSERT_TRUE(writer_->WriteChunk(*c).ok());
  }
  ASSERT_TRUE(writer_->WriteChunk(chunk("v", 0, 5)).ok());  // valid: the vehicle starts here
  Drain();

  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.chunks_received, 10);
  EXPECT_EQ(c.chunks_rejected, 9);
  EXPECT_EQ(c.rejected(RejectReason::kPlantSteps), 2);
  EXPECT_EQ(c.rejected(RejectReason::kNonFinite), 2);
  EXPECT_EQ(c.rejected(RejectReason::kGearIndex), 1);
  EXPECT_EQ(c.rejected(RejectReason::kObservationSize), 1);
  EXPECT_EQ(c.rejected(RejectReason::kRewardTerm), 1);
  EXPECT_EQ(c.rejected(RejectReason::kGearChange), 1);
  EXPECT_EQ(c.rejected(RejectReason::kVehicleId), 1);
  EXPECT_EQ(c.chunks_accepted, 1);
  EXPECT_EQ(c.steps_accepted, 5);
  EXPECT_EQ(c.vehicles, 1);
  EXPECT_EQ(c.gaps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
  EXPECT_EQ(c.sequences_inserted, 1);  // rows 0..3 (4..7 incomplete)
  EXPECT_EQ(table_->size(), 1);
}

TEST_F(DdsExperienceTest, DropsDuplicatesAndOverlapsAndCountsGaps) {
  replay::TableOptions topt;
  topt.max_size = 10000;
  topt.spec = {4, kObsSize + 5};
  IngestOptions io;
  io.sequence_length = 4;
  io.discount = discount_;
  io.max_held_chunks = 0;  // a gap is accepted at once (see HoldsAnOutOfOrderChunk... below)
  ExperienceWriterOptions wo;
  wo.chunk_steps = 8;
  wo.match_timeout = absl::Seconds(5);
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;
  auto chunk = [](uint64_t first, int n) {
    ExperienceChunkRecord c;
    c.vehicle_id = "truck-7";
    c.first_step = first;
    for (int t = 0; t < n; ++t) c.steps.push_back(MakeStep(7, static_cast<int>(first) + t, false));
    return c;
  };
  ASSERT_TRUE(writer_->WriteChunk(chunk(0, 10)).ok());  // steps 0..9
  ASSERT_TRUE(writer_->WriteChunk(chunk(0, 10)).ok());  // the same again: dropped
  ASSERT_TRUE(writer_->WriteChunk(chunk(5, 10)).ok());  // 5..9 again, 10..14 new
  ASSERT_TRUE(writer_->WriteChunk(chunk(20, 5)).ok());  // 15..19 missing
  ASSERT_TRUE(writer_->WriteChunk(chunk(22, 2)).ok());  // inside what was taken: dropped
  Drain();

  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.chunks_received, 5);
  EXPECT_EQ(c.chunks_accepted, 3);
  EXPECT_EQ(c.steps_accepted, 20);
  EXPECT_EQ(c.duplicate_chunks, 2);
  EXPECT_EQ(c.duplicate_steps, 10 + 5 + 2);
  EXPECT_EQ(c.gaps, 1);
  EXPECT_EQ(c.missing_steps, 5);
  EXPECT_EQ(c.chunks_rejected, 0);
  // Rows 0..14 give sequences ending at 3, 6, 9, 12; the gap drops 12..14; rows 20..24 give one.
  EXPECT_EQ(c.sequences_inserted, 5);
  EXPECT_EQ(table_->size(), 5);
  auto sample = table_->TrySample(200);
  ASSERT_TRUE(sample.ok());
  for (const replay::Sequence& s : *sample) {
    // Every sequence holds consecutive steps: obs[0] = 7000 + step number.
    for (int t = 1; t < s.length; ++t) EXPECT_EQ(s.at(t, 0), s.at(0, 0) + t) << s.at(0, 0);
  }
}

// A chunk that overtook the steps before it (as after a reconnect, when a new chunk can beat the
// resend of the unacknowledged ones) waits for them: no gap, nothing lost.
TEST_F(DdsExperienceTest, HoldsAnOutOfOrderChunkUntilTheStepsBeforeItArrive) {
  Start(/*sequence_length=*/4, /*chunk_steps=*/8);
  auto chunk = [](uint64_t first, int n) {
    ExperienceChunkRecord c;
    c.vehicle_id = "truck-3";
    c.first_step = first;
    for (int t = 0; t < n; ++t) c.steps.push_back(MakeStep(3, static_cast<int>(first) + t, false));
    return c;
  };
  ASSERT_TRUE(writer_->WriteChunk(chunk(0, 10)).ok());
  ASSERT_TRUE(writer_->WriteChunk(chunk(20, 5)).ok());  // early: held
  Drain();
  EXPECT_EQ(ingest_->counters().held_chunks, 1);
  EXPECT_EQ(ingest_->counters().steps_accepted, 10);
  ASSERT_TRUE(writer_->WriteChunk(chunk(5, 15)).ok());  // 5..9 again, 10..19: fills the hole
  Drain();
  const replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.held_chunks, 0);
  EXPECT_EQ(c.steps_accepted, 25);
  EXPECT_EQ(c.gaps, 0);
  EXPECT_EQ(c.missing_steps, 0);
  EXPECT_EQ(c.duplicate_steps, 5);
  EXPECT_EQ(ingest_->vehicle_counters()["truck-3"].next_step, 25u);
  // 25 consecutive rows: sequences of 4 end at 3, 6, ..., 24.
  EXPECT_EQ(c.sequences_inserted, 8);
}

TEST_F(DdsExperienceTest, AcceptsTheGapOnceAHeldChunkTimesOut) {
  replay::TableOptions topt;
  topt.max_size = 10000;
  topt.spec = {4, kObsSize + 5};
  IngestOptions io;
  io.sequence_length = 4;
  io.hold_timeout = absl::Milliseconds(200);
  ExperienceWriterOptions wo;
  wo.match_timeout = absl::Seconds(5);
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;
  ExperienceChunkRecord a, b;
  a.vehicle_id = b.vehicle_id = "truck-4";
  for (int t = 0; t < 5; ++t) a.steps.push_back(MakeStep(4, t, false));
  b.first_step = 8;
  for (int t = 8; t < 12; ++t) b.steps.push_back(MakeStep(4, t, false));
  ASSERT_TRUE(writer_->WriteChunk(a).ok());
  ASSERT_TRUE(writer_->WriteChunk(b).ok());
  Drain();
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while (ingest_->counters().gaps == 0 && absl::Now() < deadline) {
    absl::SleepFor(absl::Milliseconds(20));
  }
  const replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.gaps, 1);
  EXPECT_EQ(c.missing_steps, 3);
  EXPECT_EQ(c.steps_accepted, 9);
  EXPECT_EQ(c.held_chunks, 0);
}

// The replay side's durability in one process: an ingest with a log dies without a snapshot
// (the crash case: its table is gone), a new table and ingest on the same directory recover
// every step from the log, acknowledge it, and drop the repeats as duplicates.
TEST_F(DdsExperienceTest, RecoversTheTableAndAccountingFromTheLogAndDropsRepeats) {
  const std::string dir = (std::filesystem::path(::testing::TempDir()) /
                           ("dds_durability_" + std::to_string(getpid())))
                              .string();
  std::filesystem::remove_all(dir);
  replay::TableOptions topt;
  topt.max_size = 10000;
  topt.spec = {4, kObsSize + 5};
  IngestOptions io;
  io.sequence_length = 4;
  io.log.dir = dir;
  ExperienceWriterOptions wo;
  wo.chunk_steps = 5;
  wo.match_timeout = absl::Seconds(5);
  wo.resend_buffer_steps = 1000;
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;
  for (int t = 0; t < 23; ++t) ASSERT_TRUE(writer_->Add("a", 0, 1, MakeStep(1, t, t == 22)).ok());
  for (int t = 0; t < 12; ++t) ASSERT_TRUE(writer_->Add("b", 0, 1, MakeStep(2, t, false)).ok());
  ASSERT_TRUE(writer_->Flush().ok());
  // Acknowledged once durable: the resend buffer empties.
  ASSERT_TRUE(writer_->WaitForDurable(absl::Seconds(10)).ok()) << writer_->unacked_steps();
  EXPECT_EQ(writer_->acked_step("a"), 23u);
  EXPECT_EQ(writer_->acked_step("b"), 12u);
  const int64_t size_before = table_->size();
  const auto before = ingest_->vehicle_counters();
  EXPECT_GT(ingest_->counters().log_records, 0);
  // A snapshot covers the first part; more steps go to the log after it.
  ASSERT_TRUE(ingest_->Snapshot().ok());
  for (int t = 12; t < 20; ++t) ASSERT_TRUE(writer_->Add("b", 0, 1, MakeStep(2, t, false)).ok());
  ASSERT_TRUE(writer_->Flush().ok());
  ASSERT_TRUE(writer_->WaitForDurable(absl::Seconds(10)).ok());
  const int64_t size_after = table_->size();
  EXPECT_GT(size_after, size_before);
  writer_.reset();
  ingest_->Stop();  // no snapshot after it: as if killed
  ingest_.reset();
  table_.reset();

  auto table = replay::LoadSnapshotTable(dir, topt);
  ASSERT_TRUE(table.ok()) << table.status();
  ASSERT_NE(*table, nullptr);
  EXPECT_EQ((*table)->size(), size_before);
  table_ = std::move(*table);
  io.domain_id = domain_id_;
  io.topic = topic_;
  auto ingest = ExperienceIngest::Create(io, table_.get());
  ASSERT_TRUE(ingest.ok()) << ingest.status();
  ingest_ = std::move(*ingest);
  EXPECT_EQ(table_->size(), size_after);
  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.recovered_steps, 8);
  EXPECT_GE(c.recovery_seconds, 0.0);
  auto v = ingest_->vehicle_counters();
  EXPECT_EQ(v["a"].steps_accepted, 23);
  EXPECT_EQ(v["a"].next_step, 23u);
  EXPECT_EQ(v["b"].steps_accepted, 20);
  EXPECT_EQ(v["b"].next_step, 20u);
  EXPECT_EQ(before.at("b").steps_accepted, 12);

  // A restarted writer without a resend buffer repeats old steps: dropped, counted.
  wo.resend_buffer_steps = 0;
  wo.domain_id = domain_id_;
  wo.topic = topic_;
  auto writer = ExperienceWriter::Create(wo);
  ASSERT_TRUE(writer.ok());
  writer_ = std::move(*writer);
  ExperienceChunkRecord again;
  again.vehicle_id = "b";
  again.first_step = 15;
  for (int t = 15; t < 22; ++t) again.steps.push_back(MakeStep(2, t, false));
  ASSERT_TRUE(writer_->WriteChunk(again).ok());
  Drain();
  c = ingest_->counters();
  EXPECT_EQ(c.duplicate_steps, 5);
  EXPECT_EQ(c.steps_accepted, 2);
  EXPECT_EQ(ingest_->vehicle_counters()["b"].next_step, 22u);
  // A writer with a resend buffer that starts after the restart continues after the ack.
  wo.resend_buffer_steps = 100;
  auto late = ExperienceWriter::Create(wo);
  ASSERT_TRUE(late.ok());
  const absl::Time deadline = absl::Now() + absl::Seconds(5);
  while ((*late)->acked_step("b") != 22u && absl::Now() < deadline) {
    ASSERT_TRUE((*late)->Service().ok());
    absl::SleepFor(absl::Milliseconds(10));
  }
  EXPECT_EQ((*late)->acked_step("b"), 22u);  // TRANSIENT_LOCAL: the latest ack at once
  ASSERT_TRUE((*late)->Add("b", 1, 1, MakeStep(2, 22, false)).ok());
  EXPECT_EQ((*late)->next_step("b"), 23u);
  late->reset();
  ingest_->Stop();
  std::filesystem::remove_all(dir);
}

// The actor side: the replay service goes away and comes back (on the same data directory);
// the writer keeps what was not acknowledged, resends it when the new reader matches, and the
// restarted service ends up with every step once.
TEST_F(DdsExperienceTest, ResendsUnacknowledgedChunksToARestartedReplay) {
  const std::string dir = (std::filesystem::path(::testing::TempDir()) /
                           ("dds_resend_" + std::to_string(getpid())))
                              .string();
  std::filesystem::remove_all(dir);
  replay::TableOptions topt;
  topt.max_size = 10000;
  topt.spec = {4, kObsSize + 5};
  IngestOptions io;
  io.sequence_length = 4;
  io.log.dir = dir;
  io.domain_id = domain_id_;
  io.topic = topic_;
  ExperienceWriterOptions wo;
  wo.chunk_steps = 5;
  wo.match_timeout = absl::Seconds(5);
  wo.max_blocking = absl::Milliseconds(200);
  wo.resend_buffer_steps = 40;
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;
  int t = 0;
  for (; t < 30; ++t) ASSERT_TRUE(writer_->Add("c", 0, 1, MakeStep(5, t, false)).ok());
  ASSERT_TRUE(writer_->WaitForDurable(absl::Seconds(10)).ok());
  ingest_->Stop();  // the service goes away (no snapshot)
  ingest_.reset();
  table_.reset();
  while (writer_->matched_readers() > 0) absl::SleepFor(absl::Milliseconds(5));
  // Written to nobody; kept. The buffer (40 steps) fills: the writer waits, drops nothing.
  absl::Status s;
  for (; t < 200; ++t) {
    s = writer_->Add("c", 0, 1, MakeStep(5, t, false));
    if (!s.ok()) break;
  }
  ASSERT_TRUE(absl::IsDeadlineExceeded(s)) << s;
  EXPECT_NE(s.message().find("resend buffer is full"), std::string::npos) << s;
  EXPECT_EQ(writer_->unacked_steps(), 40);
  EXPECT_EQ(writer_->dropped_steps(), 0);
  const uint64_t published = writer_->next_step("c");

  auto table = replay::LoadSnapshotTable(dir, topt);
  ASSERT_TRUE(table.ok());
  table_ = *table ? std::move(*table) : std::move(*replay::Table::Create(topt));
  auto ingest = ExperienceIngest::Create(io, table_.get());
  ASSERT_TRUE(ingest.ok()) << ingest.status();
  ingest_ = std::move(*ingest);
  absl::Status flushed;
  const absl::Time until = absl::Now() + absl::Seconds(20);
  do {
    flushed = writer_->Flush();
  } while (absl::IsDeadlineExceeded(flushed) && absl::Now() < until);
  ASSERT_TRUE(flushed.ok()) << flushed;
  ASSERT_TRUE(writer_->WaitForDurable(absl::Seconds(20)).ok()) << writer_->unacked_steps();
  EXPECT_GE(writer_->resent_steps(), 40);
  const auto v = ingest_->vehicle_counters();
  EXPECT_EQ(v.at("c").steps_accepted, static_cast<int64_t>(published));
  EXPECT_EQ(v.at("c").missing_steps, 0);
  EXPECT_EQ(v.at("c").next_step, published);
  writer_.reset();
  ingest_->Stop();
  std::filesystem::remove_all(dir);
}

// Found by fuzz/dds_chunk_fuzz.cc: a vehicle that jumps to a step number near 2^64 made the
// gap's missing-step count wrap negative, and two such jumps overflowed the int64 counters
// (undefined behaviour). The counts now saturate at INT64_MAX.
TEST_F(DdsExperienceTest, GapsToStepNumbersNear2To64SaturateTheCounters) {
  replay::TableOptions topt;
  topt.max_size = 10000;
  topt.spec = {4, kObsSize + 5};
  IngestOptions io;
  io.sequence_length = 4;
  io.max_held_chunks = 0;  // the jump is a gap at once, not a held chunk
  ExperienceWriterOptions wo;
  wo.match_timeout = absl::Seconds(5);
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;
  constexpr uint64_t kFar = std::numeric_limits<uint64_t>::max() - 1;
  constexpr int64_t kMax = std::numeric_limits<int64_t>::max();
  for (const char* id : {"truck-a", "truck-b"}) {
    for (uint64_t first : {uint64_t{0}, kFar}) {
      ExperienceChunkRecord c;
      c.vehicle_id = id;
      c.first_step = first;
      c.steps.push_back(MakeStep(1, 0, false));
      ASSERT_TRUE(writer_->WriteChunk(c).ok());
    }
  }
  Drain();
  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.chunks_received, 4);
  EXPECT_EQ(c.chunks_accepted, 4);
  EXPECT_EQ(c.gaps, 2);
  EXPECT_EQ(c.missing_steps, kMax);
  EXPECT_EQ(c.steps_accepted, 4);
  for (const auto& [id, v] : ingest_->vehicle_counters()) {
    EXPECT_EQ(v.missing_steps, kMax) << id;
    EXPECT_EQ(v.next_step, kFar + 1) << id;
  }
  EXPECT_EQ(ingest_->vehicle_counters().size(), 2u);
}

TEST_F(DdsExperienceTest, WriterSplitsChunksAtSizeEpisodeAndPolicyVersion) {
  Start(/*sequence_length=*/4, /*chunk_steps=*/4);
  for (int t = 0; t < 10; ++t) ASSERT_TRUE(writer_->Add("a", 0, 1, MakeStep(0, t, false)).ok());
  EXPECT_EQ(writer_->chunks_written(), 2);                            // 0..3, 4..7; 8..9 buffered
  ASSERT_TRUE(writer_->Add("a", 0, 2, MakeStep(0, 10, false)).ok());  // new version: 8..9 out
  EXPECT_EQ(writer_->chunks_written(), 3);
  ASSERT_TRUE(writer_->Add("a", 1, 2, MakeStep(0, 11, false)).ok());  // new episode: 10 out
  EXPECT_EQ(writer_->chunks_written(), 4);
  ASSERT_TRUE(writer_->Add("a", 1, 2, MakeStep(0, 12, true)).ok());  // done: 11..12 out
  EXPECT_EQ(writer_->chunks_written(), 5);
  ASSERT_TRUE(writer_->Flush().ok());  // nothing left
  EXPECT_EQ(writer_->chunks_written(), 5);
  EXPECT_EQ(writer_->steps_written(), 13);
  EXPECT_EQ(writer_->next_step("a"), 13u);
  Drain();
  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, 13);
  EXPECT_EQ(c.gaps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
  // Episode 0: rows 0..10 give sequences ending at 3, 6, 9; episode 1 has 2 rows.
  EXPECT_EQ(c.sequences_inserted, 3);
}

TEST_F(DdsExperienceTest, CarriesAChunkOfTheMostSteps) {
  Start(/*sequence_length=*/16, /*chunk_steps=*/4096);
  for (int t = 0; t < 4096; ++t) ASSERT_TRUE(writer_->Add("big", 0, 0, MakeStep(2, t, false)).ok());
  EXPECT_EQ(writer_->chunks_written(), 1);  // about 270 kB
  Drain();
  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, 4096);
  EXPECT_EQ(c.sequences_inserted, 4095 / 15);
}

TEST_F(DdsExperienceTest, StopsPromptlyAndTwice) {
  Start(/*sequence_length=*/4, /*chunk_steps=*/4);
  ASSERT_TRUE(writer_->WaitForReader(absl::Seconds(5)));
  const absl::Time start = absl::Now();
  ingest_->Stop();
  ingest_->Stop();
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  EXPECT_EQ(ingest_->counters().chunks_received, 0);
}

// A full rate limiter backs the stream up: the ingest waits in Table::Insert, proceeds when a
// sample makes room, and Stop() still returns promptly, counting the sequence it gave up.
TEST_F(DdsExperienceTest, WaitsForTheRateLimiterAndStillStopsPromptly) {
  replay::TableOptions topt;
  topt.spec = {4, kObsSize + 5};
  topt.rate_limiter.samples_per_insert = 1.0;
  topt.rate_limiter.error_buffer = 1.0;
  IngestOptions io;
  io.sequence_length = 4;
  StartWith(topt, io, ExperienceWriterOptions());
  if (HasFatalFailure()) return;

  ExperienceChunkRecord c;
  c.vehicle_id = "slow";
  for (int t = 0; t < 10; ++t) c.steps.push_back(MakeStep(1, t, false));  // 3 sequences
  ASSERT_TRUE(writer_->WriteChunk(c).ok());
  // Waits until the table holds `size` sequences and the next insert is blocked.
  auto blocked_at = [&](int64_t size) {
    const absl::Time deadline = absl::Now() + absl::Seconds(5);
    auto done = [&] {
      replay::TableInfo info = table_->Info();
      return info.size == size && info.waiting_inserters == 1;
    };
    while (!done() && absl::Now() < deadline) absl::SleepFor(absl::Milliseconds(2));
    return done();
  };
  ASSERT_TRUE(blocked_at(1));              // the second sequence waits
  ASSERT_TRUE(table_->TrySample(1).ok());  // room for one more
  ASSERT_TRUE(blocked_at(2));              // now the third waits
  const absl::Time start = absl::Now();
  ingest_->Stop();
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  replay::IngestCounters counters = ingest_->counters();
  EXPECT_EQ(counters.chunks_received, 1);
  EXPECT_EQ(counters.sequences_inserted, 2);
  EXPECT_EQ(counters.insert_failures, 1);
}

// Back-pressure: with the table's inserts held back by the rate limiter and a small reader
// cache, the writer's writes block and return DeadlineExceeded, every step stays with the
// writer, and once the learner samples again everything arrives, in order, once.
TEST_F(DdsExperienceTest, BackPressureBlocksTheWriterAndLosesNothing) {
  replay::TableOptions topt;
  topt.spec = {4, kObsSize + 5};
  topt.max_size = 100000;
  topt.rate_limiter.samples_per_insert = 1.0;
  topt.rate_limiter.error_buffer = 2.0;
  IngestOptions io;
  io.sequence_length = 4;
  io.max_pending_chunks = 4;
  ExperienceWriterOptions wo;
  wo.chunk_steps = 10;
  wo.max_blocking = absl::Milliseconds(200);
  StartWith(topt, io, wo);
  if (HasFatalFailure()) return;

  int t = 0;
  absl::Status s;
  const absl::Time deadline = absl::Now() + absl::Seconds(20);
  for (; t < 200000 && absl::Now() < deadline; ++t) {
    s = writer_->Add("truck", 0, 1, MakeStep(1, t, false));
    if (!s.ok()) break;
  }
  ASSERT_TRUE(absl::IsDeadlineExceeded(s)) << "no back-pressure after " << t << " steps: " << s;
  EXPECT_TRUE(writer_->has_pending());
  const uint64_t taken = writer_->next_step("truck");
  EXPECT_EQ(taken, static_cast<uint64_t>(t + 1));
  // The learner samples: inserts go on, and with them the writes.
  std::atomic<bool> sampling{true};
  std::thread learner([&] {
    while (sampling.load()) {
      if (!table_->Sample(1, absl::Milliseconds(50)).ok()) absl::SleepFor(absl::Milliseconds(1));
    }
  });
  absl::Status flushed;
  const absl::Time until = absl::Now() + absl::Seconds(30);
  do {
    flushed = writer_->Flush();
  } while (absl::IsDeadlineExceeded(flushed) && absl::Now() < until);
  EXPECT_TRUE(flushed.ok()) << flushed;
  EXPECT_TRUE(writer_->WaitForAcks(absl::Seconds(10)).ok());
  const absl::Time wait = absl::Now() + absl::Seconds(10);
  while (ingest_->counters().steps_accepted < static_cast<int64_t>(taken) && absl::Now() < wait) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  sampling.store(false);
  learner.join();
  const replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, static_cast<int64_t>(taken));
  EXPECT_EQ(c.missing_steps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
}

// Writer and ingest in two processes: the samples cross the loopback network (within one
// process Cyclone delivers locally).
TEST_F(DdsExperienceTest, ChunksFromAnotherProcessCrossLoopback) {
  constexpr int kSteps = 61;  // 4 sequences of 16 per vehicle
  // Fork before this process creates any DDS entity.
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ExperienceWriterOptions wo;
    wo.domain_id = domain_id_;
    wo.topic = topic_;
    wo.chunk_steps = 10;
    wo.match_timeout = absl::Seconds(8);
    auto writer = ExperienceWriter::Create(wo);
    if (!writer.ok()) _exit(2);
    for (int t = 0; t < kSteps; ++t) {
      for (int v = 0; v < 3; ++v) {
        if (!(*writer)->Add("remote-" + std::to_string(v), 0, 1, MakeStep(v, t, false)).ok()) {
          _exit(3);
        }
      }
    }
    if (!(*writer)->Flush().ok()) _exit(4);
    // One chunk of the most steps: about 270 kB, which DDS sends in fragments.
    ExperienceChunkRecord big;
    big.vehicle_id = "remote-big";
    for (int t = 0; t < 4096; ++t) big.steps.push_back(MakeStep(9, t, false));
    if (!(*writer)->WriteChunk(big).ok()) _exit(6);
    if (!(*writer)->WaitForAcks(absl::Seconds(8)).ok()) _exit(5);
    writer->reset();
    _exit(0);
  }
  replay::TableOptions topt;
  topt.spec = {16, kObsSize + 5};
  auto table = replay::Table::Create(topt);
  ASSERT_TRUE(table.ok());
  table_ = std::move(*table);
  IngestOptions io;
  io.domain_id = domain_id_;
  io.topic = topic_;
  auto ingest = ExperienceIngest::Create(io, table_.get());
  ASSERT_TRUE(ingest.ok()) << ingest.status();
  ingest_ = std::move(*ingest);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  // 7 chunks per vehicle (6 of 10 steps and a flushed one of 1), and the big one.
  ASSERT_TRUE(ingest_->WaitForChunks(22, absl::Seconds(5)));
  replay::IngestCounters c = ingest_->counters();
  EXPECT_EQ(c.steps_accepted, 3 * kSteps + 4096);
  EXPECT_EQ(c.missing_steps, 0);
  EXPECT_EQ(c.duplicate_steps, 0);
  EXPECT_EQ(c.chunks_rejected, 0);
  EXPECT_EQ(c.vehicles, 4);
  EXPECT_EQ(c.sequences_inserted, 12 + 4095 / 15);
  EXPECT_EQ(table_->size(), 12 + 4095 / 15);
}

TEST(DdsIngestOptionsTest, RejectsBadOptionsAndAMismatchedTable) {
  IngestOptions o;
  o.obs_size = 5;
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  o = IngestOptions();
  o.domain_id = 231;
  EXPECT_EQ(o.Validate().code(), absl::StatusCode::kInvalidArgument);
  replay::TableOptions topt;
  topt.spec = {16, 7};  // not 6 + 5
  auto table = replay::Table::Create(topt);
  ASSERT_TRUE(table.ok());
  auto ingest = ExperienceIngest::Create(IngestOptions(), table->get());
  EXPECT_EQ(ingest.status().code(), absl::StatusCode::kInvalidArgument);
  ExperienceWriterOptions wo;
  wo.chunk_steps = 0;
  EXPECT_EQ(wo.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(DdsIngestOptionsTest, ReasonNamesAreMetricLabels) {
  EXPECT_STREQ(replay::RejectReasonName(RejectReason::kNonFinite), "non_finite");
  EXPECT_STREQ(replay::RejectReasonName(RejectReason::kObservationSize), "observation_size");
  EXPECT_STREQ(replay::RejectReasonName(RejectReason::kGearIndex), "gear_index");
  EXPECT_STREQ(replay::RejectReasonName(RejectReason::kPlantSteps), "plant_steps");
}

}  // namespace
}  // namespace rpl
