#include "replay/ingest_core.h"

#include <unistd.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

constexpr int kObs = 4;
constexpr int kLength = 3;

std::string TempDir() {
  const auto d = std::filesystem::path(::testing::TempDir()) /
                 (std::string("ingest_core_") +
                  ::testing::UnitTest::GetInstance()->current_test_info()->name() + "_" +
                  std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  return d.string();
}

// `n` steps of vehicle `id` from `first`; step k's reward is -(first + k) so that rows can be
// traced back to their step.
LoggedChunk Chunk(const std::string& id, uint64_t first, int n, uint64_t episode = 0) {
  LoggedChunk c;
  c.vehicle_id = id;
  c.episode = episode;
  c.first_step = first;
  c.obs_size = kObs;
  c.observations.assign(size_t(n) * kObs, 0.5f);
  c.action_torque.assign(n, 0.1f);
  c.reward.resize(n);
  for (int k = 0; k < n; ++k) c.reward[k] = -float(first + k);
  c.log_prob.assign(n, -1.0f);
  c.action_gear.assign(n, 1);
  c.done.assign(n, 0);
  c.plant_steps.assign(n, 1);
  return c;
}

std::unique_ptr<Table> MakeTable() {
  TableOptions o;
  o.max_size = 1000;
  o.spec = {kLength, kObs + 5};
  auto t = Table::Create(o);
  EXPECT_TRUE(t.ok()) << t.status();
  return *std::move(t);
}

struct Acks {
  std::map<std::string, uint64_t> last;
  int count = 0;
  IngestCore::AckFn Fn() {
    return [this](const std::string& id, uint64_t next) {
      last[id] = next;
      ++count;
    };
  }
};

IngestCoreOptions Options() {
  IngestCoreOptions o;
  o.obs_size = kObs;
  o.sequence_length = kLength;
  o.max_held_chunks = 4;
  o.hold_timeout = absl::Hours(1);
  return o;
}

// In order, repeated and rejected chunks: what is taken, dropped and counted, per vehicle; the
// acks follow the steps taken (no log: once they are in the table).
TEST(IngestCoreTest, TakesStepsInOrderDropsRepeatsAndCountsRejects) {
  auto table = MakeTable();
  Acks acks;
  IngestCore core(Options(), table.get(), acks.Fn());
  ASSERT_TRUE(core.Recover().ok());
  core.Offer(Chunk("t1", 0, 4));
  core.Offer(Chunk("t1", 2, 4));  // steps 2, 3 again, then 4, 5
  core.Offer(Chunk("t1", 0, 2));  // all taken already
  core.Offer(Chunk("t2", 100, 2));
  core.Reject(RejectReason::kNonFinite);
  core.MaybeAck();
  const IngestCounters c = core.counters();
  EXPECT_EQ(c.chunks_received, 5);
  EXPECT_EQ(c.chunks_accepted, 3);
  EXPECT_EQ(c.steps_accepted, 8);
  EXPECT_EQ(c.duplicate_chunks, 1);
  EXPECT_EQ(c.duplicate_steps, 4);
  EXPECT_EQ(c.rejected(RejectReason::kNonFinite), 1);
  EXPECT_EQ(c.vehicles, 2);
  EXPECT_EQ(c.gaps, 0);
  // t1: 6 consecutive steps give sequences 0-2 and 2-4 (each ends on the step the next one
  // starts with, for its bootstrap); t2: 2 steps, none yet.
  EXPECT_EQ(c.sequences_inserted, 2);
  EXPECT_EQ(table->size(), 2);
  const auto v = core.vehicle_counters();
  EXPECT_EQ(v.at("t1").next_step, 6u);
  EXPECT_EQ(v.at("t1").duplicate_steps, 4);
  EXPECT_EQ(v.at("t2").next_step, 102u);
  EXPECT_EQ(acks.last.at("t1"), 6u);
  EXPECT_EQ(acks.last.at("t2"), 102u);
  const int sent = acks.count;
  core.MaybeAck();  // nothing moved: no new acks
  EXPECT_EQ(acks.count, sent);
}

// A chunk that starts after the expected step waits for the steps in between; when they come,
// both are taken without a gap; when they do not, the hold runs out and the gap is counted.
TEST(IngestCoreTest, HoldsAChunkThatOvertookTheStepsBeforeIt) {
  auto table = MakeTable();
  IngestCoreOptions o = Options();
  o.hold_timeout = absl::Milliseconds(1);
  IngestCore core(o, table.get(), nullptr);
  ASSERT_TRUE(core.Recover().ok());
  core.Offer(Chunk("t1", 0, 2));
  core.Offer(Chunk("t1", 4, 2));  // overtook steps 2, 3
  EXPECT_EQ(core.counters().held_chunks, 1);
  core.Offer(Chunk("t1", 2, 2));  // the resend arrives: 2..5 in order
  EXPECT_EQ(core.counters().held_chunks, 0);
  EXPECT_EQ(core.counters().gaps, 0);
  EXPECT_EQ(core.vehicle_counters().at("t1").next_step, 6u);

  core.Offer(Chunk("t1", 10, 2));  // steps 6..9 never come
  absl::SleepFor(absl::Milliseconds(5));
  core.ExpireHolds();
  const IngestCounters c = core.counters();
  EXPECT_EQ(c.held_chunks, 0);
  EXPECT_EQ(c.gaps, 1);
  EXPECT_EQ(c.missing_steps, 4);
  EXPECT_EQ(core.vehicle_counters().at("t1").next_step, 12u);
}

// With a log: a new core over the same directory (and the table of its snapshot) knows every
// vehicle's next step, so a resend after the restart is dropped as a duplicate, not stored
// twice; steps logged after the snapshot are replayed.
TEST(IngestCoreTest, RecoversFromItsLogAndSnapshot) {
  const std::string dir = TempDir();
  IngestCoreOptions o = Options();
  o.log.dir = dir;
  int64_t stored = 0;
  {
    auto table = MakeTable();
    Acks acks;
    IngestCore core(o, table.get(), acks.Fn());
    ASSERT_TRUE(core.Recover().ok());
    core.Offer(Chunk("t1", 0, 5));
    ASSERT_TRUE(core.Snapshot().ok());
    core.Offer(Chunk("t1", 5, 3));  // after the snapshot: in the log only
    core.Sync();
    core.MaybeAck();
    EXPECT_EQ(acks.last.at("t1"), 8u);
    stored = table->size();
    EXPECT_EQ(stored, 3);  // steps 0-2, 2-4, 4-6
  }
  TableOptions to;
  to.max_size = 1000;
  to.spec = {kLength, kObs + 5};
  auto loaded = LoadSnapshotTable(dir, to);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_NE(*loaded, nullptr);
  EXPECT_EQ((*loaded)->size(), 2);  // the snapshot's: steps 0-2, 2-4
  IngestCore again(o, loaded->get(), nullptr);
  ASSERT_TRUE(again.Recover().ok());
  EXPECT_EQ(again.counters().recovered_steps, 3);
  EXPECT_EQ(again.vehicle_counters().at("t1").next_step, 8u);
  EXPECT_EQ((*loaded)->size(), stored);
  again.Offer(Chunk("t1", 5, 3));  // the actor resends what it had not seen acknowledged
  EXPECT_EQ(again.counters().duplicate_steps, 3);
  EXPECT_EQ((*loaded)->size(), stored);
  std::filesystem::remove_all(dir);
}

TEST(IngestCoreTest, SnapshotWithoutALogIsAnError) {
  auto table = MakeTable();
  IngestCore core(Options(), table.get(), nullptr);
  EXPECT_EQ(core.Snapshot().code(), absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace rpl::replay
