#include "replay/table.h"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

using ::testing::HasSubstr;

constexpr absl::Duration kShort = absl::Milliseconds(20);
constexpr absl::Duration kLong = absl::Seconds(10);

TableOptions Options(int64_t max_size, int length = 2, int width = 3) {
  TableOptions options;
  options.max_size = max_size;
  options.spec = {length, width};
  options.seed = 7;
  return options;
}

// A sequence of the given shape whose every value is `value`.
Sequence Seq(float value, int length = 2, int width = 3, std::string source = "truck-1") {
  Sequence s;
  s.length = length;
  s.width = width;
  s.source = std::move(source);
  s.data.assign(static_cast<size_t>(length) * width, value);
  return s;
}

// TrySample(n), which must succeed; the value by copy (a range-for over *TrySample(n) would
// dangle: the StatusOr temporary dies before the loop body runs).
std::vector<Sequence> MustSample(Table* table, int n) {
  absl::StatusOr<std::vector<Sequence>> batch = table->TrySample(n);
  EXPECT_TRUE(batch.ok()) << batch.status();
  return batch.ok() ? *std::move(batch) : std::vector<Sequence>();
}

std::unique_ptr<Table> MakeTable(const TableOptions& options) {
  absl::StatusOr<std::unique_ptr<Table>> table = Table::Create(options);
  EXPECT_TRUE(table.ok()) << table.status();
  return *std::move(table);
}

class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "replay_test_XXXXXX").string();
    path_ = ::mkdtemp(tmpl.data());
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
void WriteAll(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

TEST(TableOptionsTest, ErrorsNameTheFieldAndItsValue) {
  TableOptions options = Options(10);
  EXPECT_TRUE(options.Validate().ok());
  options.max_size = 0;
  EXPECT_THAT(options.Validate().message(), HasSubstr("max_size (0) has to be >= 1"));
  options = Options(10, 0, 3);
  EXPECT_THAT(options.Validate().message(), HasSubstr("spec.length (0) has to be >= 1"));
  options = Options(10);
  options.rate_limiter.min_size_to_sample = 11;
  EXPECT_THAT(options.Validate().message(),
              HasSubstr("rate_limiter.min_size_to_sample (11) has to be <= max_size (10)"));
  options.rate_limiter.min_size_to_sample = 0;
  EXPECT_THAT(options.Validate().message(), HasSubstr("rate_limiter.min_size_to_sample (0)"));
  EXPECT_EQ(Table::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(TableTest, FifoEvictionKeepsTheNewestMaxSize) {
  auto table = MakeTable(Options(3));
  for (int i = 1; i <= 5; ++i) ASSERT_TRUE(table->TryInsert(Seq(i)).ok());
  EXPECT_EQ(table->size(), 3);
  EXPECT_EQ(table->inserts(), 5);
  EXPECT_EQ(table->Info().evictions, 2);
  std::set<float> seen;
  absl::StatusOr<std::vector<Sequence>> batch = table->TrySample(200);
  ASSERT_TRUE(batch.ok()) << batch.status();
  for (const Sequence& s : *batch) seen.insert(s.data[0]);
  EXPECT_EQ(seen, (std::set<float>{3, 4, 5}));
}

TEST(TableTest, AssignsIncreasingKeysAndKeepsTheMetadata) {
  auto table = MakeTable(Options(1));
  Sequence s = Seq(1.5f, 2, 3, "truck-42");
  s.key = 999;  // ignored
  s.data[4] = -2.0f;
  ASSERT_TRUE(table->TryInsert(s).ok());
  absl::StatusOr<std::vector<Sequence>> batch = table->TrySample(1);
  ASSERT_TRUE(batch.ok());
  EXPECT_EQ((*batch)[0].key, 1u);
  EXPECT_EQ((*batch)[0].source, "truck-42");
  EXPECT_EQ((*batch)[0].at(1, 1), -2.0f);
  ASSERT_TRUE(table->TryInsert(Seq(2)).ok());
  EXPECT_EQ(MustSample(table.get(), 1)[0].key, 2u);
}

TEST(TableTest, UniformSamplingCoversAllItemsRoughlyUniformly) {
  constexpr int kItems = 20;
  constexpr int kDraws = 20000;
  auto table = MakeTable(Options(kItems));
  for (int i = 0; i < kItems; ++i) ASSERT_TRUE(table->TryInsert(Seq(i)).ok());
  std::vector<int> counts(kItems, 0);
  for (int b = 0; b < kDraws / 100; ++b) {
    absl::StatusOr<std::vector<Sequence>> batch = table->TrySample(100);
    ASSERT_TRUE(batch.ok());
    for (const Sequence& s : *batch) ++counts[static_cast<int>(s.data[0])];
  }
  const double expected = static_cast<double>(kDraws) / kItems;
  double chi2 = 0;
  for (int c : counts) chi2 += (c - expected) * (c - expected) / expected;
  // 19 degrees of freedom: P(chi2 > 43.8) = 0.001.
  EXPECT_LT(chi2, 43.8);
  EXPECT_EQ(table->samples(), kDraws);
}

TEST(TableTest, SamplingIsDeterministicGivenTheSeed) {
  auto draw = [](uint64_t seed) {
    TableOptions options = Options(50);
    options.seed = seed;
    auto table = MakeTable(options);
    std::vector<uint64_t> keys;
    for (int i = 0; i < 80; ++i) {
      EXPECT_TRUE(table->TryInsert(Seq(i)).ok());
      if (i % 7 == 0) {
        for (const Sequence& s : MustSample(table.get(), 3)) keys.push_back(s.key);
      }
    }
    return keys;
  };
  EXPECT_EQ(draw(11), draw(11));
  EXPECT_NE(draw(11), draw(12));
}

TEST(TableTest, RejectsWrongShapeAndNonFiniteValuesWithoutChangingAnything) {
  auto table = MakeTable(Options(2));
  ASSERT_TRUE(table->TryInsert(Seq(1)).ok());
  ASSERT_TRUE(table->TryInsert(Seq(2)).ok());
  const TableInfo before = table->Info();

  absl::Status s = table->TryInsert(Seq(3, 3, 3));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("length 3, width 3) differs from the table's spec"));
  Sequence short_data = Seq(3);
  short_data.data.pop_back();
  EXPECT_THAT(table->TryInsert(short_data).message(), HasSubstr("holds 5 floats, expected"));
  Sequence nan = Seq(3);
  nan.data[4] = std::nanf("");
  s = table->Insert(nan, kShort);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("step 1, column 1 is not finite"));
  Sequence inf = Seq(3);
  inf.data[0] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(table->TryInsert(inf).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(table->TryInsert(Seq(3, 2, 3, std::string(kMaxSourceBytes + 1, 'x'))).code(),
            absl::StatusCode::kInvalidArgument);

  const TableInfo after = table->Info();
  EXPECT_EQ(after.size, before.size);
  EXPECT_EQ(after.inserts, before.inserts);
  EXPECT_EQ(after.evictions, 0);
  for (const Sequence& seq : MustSample(table.get(), 50)) EXPECT_LE(seq.data[0], 2.0f);
}

TEST(TableTest, BlocksSamplesUntilMinSizeReached) {
  TableOptions options = Options(10);
  options.rate_limiter.min_size_to_sample = 3;
  auto table = MakeTable(options);
  ASSERT_TRUE(table->TryInsert(Seq(1)).ok());
  ASSERT_TRUE(table->TryInsert(Seq(2)).ok());
  EXPECT_EQ(table->TrySample(1).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(table->Sample(1, kShort).status().code(), absl::StatusCode::kDeadlineExceeded);
  ASSERT_TRUE(table->TryInsert(Seq(3)).ok());
  EXPECT_TRUE(table->TrySample(1).ok());
}

TEST(TableTest, EnforcesSamplesPerInsertWithinTheErrorBuffer) {
  TableOptions options = Options(100);
  options.rate_limiter = {.samples_per_insert = 2, .min_size_to_sample = 1, .error_buffer = 4};
  auto table = MakeTable(options);
  // Insert 10 and sample greedily in between, as a single-threaded learner loop would.
  int64_t sampled = 0;
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(table->TryInsert(Seq(i)).ok()) << "insert " << i;
    while (table->TrySample(1).ok()) ++sampled;
  }
  EXPECT_EQ(sampled, 24);  // 10 * 2 + 4
  EXPECT_EQ(table->samples(), 24);
  EXPECT_EQ(table->Sample(1, kShort).status().code(), absl::StatusCode::kDeadlineExceeded);
}

TEST(TableTest, BlockedInsertTimesOutWithDeadlineExceeded) {
  TableOptions options = Options(100);
  options.rate_limiter = {.samples_per_insert = 2, .min_size_to_sample = 1, .error_buffer = 4};
  auto table = MakeTable(options);
  ASSERT_TRUE(table->TryInsert(Seq(1)).ok());
  ASSERT_TRUE(table->TryInsert(Seq(2)).ok());
  EXPECT_EQ(table->TryInsert(Seq(3)).code(), absl::StatusCode::kResourceExhausted);
  const absl::Time start = absl::Now();
  absl::Status s = table->Insert(Seq(3), kShort);
  EXPECT_EQ(s.code(), absl::StatusCode::kDeadlineExceeded);
  EXPECT_GE(absl::Now() - start, kShort);
  EXPECT_EQ(table->size(), 2);
  ASSERT_TRUE(table->TrySample(2).ok());
  EXPECT_TRUE(table->Insert(Seq(3), kShort).ok());
}

TEST(TableTest, RejectsSampleBatchesTheRateLimiterCanNeverAllow) {
  TableOptions options = Options(100);
  options.rate_limiter = {.samples_per_insert = 2, .min_size_to_sample = 1, .error_buffer = 4};
  auto table = MakeTable(options);
  EXPECT_EQ(table->Sample(7, kShort).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(table->TrySample(0).status().message(), HasSubstr("n (0) has to be >= 1"));
}

TEST(TableTest, SampleBlockedInAnotherThreadProceedsWhenAnInsertArrives) {
  auto table = MakeTable(Options(10));
  absl::StatusOr<std::vector<Sequence>> result;
  std::thread sampler([&] { result = table->Sample(2, kLong); });
  while (table->Info().waiting_samplers == 0) absl::SleepFor(absl::Milliseconds(1));
  ASSERT_TRUE(table->Insert(Seq(5), kShort).ok());
  sampler.join();
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->size(), 2u);
  EXPECT_EQ((*result)[0].data[0], 5.0f);
}

TEST(TableTest, CloseWakesABlockedSamplerInAnotherThread) {
  auto table = MakeTable(Options(10));
  absl::StatusOr<std::vector<Sequence>> result;
  std::thread sampler([&] { result = table->Sample(1, absl::InfiniteDuration()); });
  while (table->Info().waiting_samplers == 0) absl::SleepFor(absl::Milliseconds(1));
  table->Close();
  sampler.join();
  EXPECT_EQ(result.status().code(), absl::StatusCode::kCancelled);
  EXPECT_TRUE(table->Info().closed);
  EXPECT_EQ(table->Info().waiting_samplers, 0);
  EXPECT_EQ(table->TryInsert(Seq(1)).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(table->Sample(1, kShort).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(TableTest, CloseWakesABlockedInserterInAnotherThread) {
  TableOptions options = Options(10);
  options.rate_limiter = {.samples_per_insert = 1, .min_size_to_sample = 1, .error_buffer = 1};
  auto table = MakeTable(options);
  ASSERT_TRUE(table->TryInsert(Seq(1)).ok());
  absl::Status result;
  std::thread inserter([&] { result = table->Insert(Seq(2), absl::InfiniteDuration()); });
  while (table->Info().waiting_inserters == 0) absl::SleepFor(absl::Milliseconds(1));
  table->Close();
  inserter.join();
  EXPECT_EQ(result.code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(table->size(), 1);
}

TEST(TableTest, ConcurrentInsertersAndSamplersFinishAndCountsAddUp) {
  constexpr int kInserters = 3, kInsertsEach = 200;
  constexpr int kSamplers = 2, kSamplesEach = 300;  // 600 samples for 600 inserts at spi 1
  TableOptions options = Options(50);
  options.rate_limiter = {.samples_per_insert = 1, .min_size_to_sample = 5, .error_buffer = 10};
  auto table = MakeTable(options);
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kInserters; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < kInsertsEach; ++i) {
        absl::Status s = table->Insert(Seq(t, 2, 3, absl::StrCat("inserter-", t)), kLong);
        if (!s.ok()) ++failures;
      }
    });
  }
  for (int t = 0; t < kSamplers; ++t) {
    threads.emplace_back([&] {
      for (int i = 0; i < kSamplesEach; ++i) {
        absl::StatusOr<std::vector<Sequence>> batch = table->Sample(1, kLong);
        if (!batch.ok() || batch->size() != 1 || batch->front().data.size() != 6) ++failures;
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  const TableInfo info = table->Info();
  EXPECT_EQ(info.inserts, kInserters * kInsertsEach);
  EXPECT_EQ(info.samples, kSamplers * kSamplesEach);
  EXPECT_EQ(info.size, 50);
  EXPECT_EQ(info.evictions, kInserters * kInsertsEach - 50);
  EXPECT_EQ(info.waiting_inserters + info.waiting_samplers, 0);
}

TEST(TableCheckpointTest, SaveLoadRoundTripIsIdentical) {
  TempDir dir;
  const std::string path = dir.file("replay.rplr");
  TableOptions options = Options(4);
  auto table = MakeTable(options);
  for (int i = 0; i < 6; ++i) {
    Sequence s = Seq(i, 2, 3, absl::StrCat("truck-", i));
    s.data[1] = -0.0f;
    s.data[5] = 1e-38f * i;
    ASSERT_TRUE(table->TryInsert(s).ok());
  }
  ASSERT_TRUE(table->TrySample(5).ok());
  ASSERT_TRUE(table->Save(path).ok());

  absl::StatusOr<std::unique_ptr<Table>> loaded = Table::Load(path, options);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  const TableInfo a = table->Info(), b = (*loaded)->Info();
  EXPECT_EQ(b.size, a.size);
  EXPECT_EQ(b.inserts, 6);
  EXPECT_EQ(b.samples, 5);
  EXPECT_EQ(b.evictions, 2);
  // The same sequences: sample enough to see all of them and compare by key.
  auto by_key = [](Table* t) {
    std::map<uint64_t, Sequence> out;
    for (const Sequence& s : MustSample(t, 400)) out.emplace(s.key, s);
    return out;
  };
  const auto original = by_key(table.get());
  ASSERT_EQ(original.size(), 4u);
  EXPECT_EQ(by_key(loaded->get()), original);
  // Keys continue where they stopped.
  ASSERT_TRUE((*loaded)->TryInsert(Seq(9)).ok());
  for (const Sequence& s : MustSample(loaded->get(), 400)) EXPECT_LE(s.key, 7u);
  EXPECT_EQ(std::signbit(original.begin()->second.data[1]), true);
}

TEST(TableCheckpointTest, SavedBytesAreStable) {
  TempDir dir;
  auto table = MakeTable(Options(4, 1, 1));
  ASSERT_TRUE(table->TryInsert(Seq(1, 1, 1, "ab")).ok());
  ASSERT_TRUE(table->Save(dir.file("a")).ok());
  auto loaded = Table::Load(dir.file("a"), Options(4, 1, 1));
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_TRUE((*loaded)->Save(dir.file("b")).ok());
  const std::string bytes = ReadAll(dir.file("a"));
  EXPECT_EQ(ReadAll(dir.file("b")), bytes);
  // Header 64 bytes + key 8 + source size 4 + "ab" 2 + one float 4 + checksum 8.
  EXPECT_EQ(bytes.size(), 64u + 8 + 4 + 2 + 4 + 8);
  EXPECT_EQ(bytes.substr(0, 4), "RPLR");
  // No temporary file is left beside the checkpoints.
  std::set<std::string> names;
  for (const auto& entry : std::filesystem::directory_iterator(dir.file("")))
    names.insert(entry.path().filename().string());
  EXPECT_EQ(names, (std::set<std::string>{"a", "b"}));
}

class CorruptCheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto table = MakeTable(Options(8));
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(table->TryInsert(Seq(i)).ok());
    ASSERT_TRUE(table->Save(path_).ok());
    bytes_ = ReadAll(path_);
  }
  absl::Status LoadBytes(const std::string& bytes, TableOptions options = Options(8)) {
    WriteAll(path_, bytes);
    return Table::Load(path_, options).status();
  }

  TempDir dir_;
  std::string path_ = dir_.file("replay.rplr");
  std::string bytes_;
};

TEST_F(CorruptCheckpointTest, FlippedByteIsAChecksumMismatch) {
  for (size_t at : {size_t{24}, size_t{70}, bytes_.size() - 20, bytes_.size() - 1}) {
    std::string bad = bytes_;
    bad[at] ^= 0x10;
    absl::Status s = LoadBytes(bad);
    EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss) << at;
    EXPECT_THAT(s.message(), HasSubstr("checksum mismatch")) << at;
    EXPECT_THAT(s.message(), HasSubstr(path_));
  }
}

TEST_F(CorruptCheckpointTest, TruncatedFileSaysTruncated) {
  for (size_t size : {size_t{0}, size_t{3}, size_t{10}, size_t{40}, bytes_.size() - 1}) {
    absl::Status s = LoadBytes(bytes_.substr(0, size));
    EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss) << size;
    if (size >= 16) {
      EXPECT_THAT(s.message(), HasSubstr("truncated")) << size;
    }
  }
}

TEST_F(CorruptCheckpointTest, WrongMagicIsNotACheckpoint) {
  std::string bad = bytes_;
  bad[0] = 'X';
  absl::Status s = LoadBytes(bad);
  EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(s.message(), HasSubstr("not an rpl replay checkpoint"));
}

TEST_F(CorruptCheckpointTest, UnknownVersionIsUnimplemented) {
  std::string bad = bytes_;
  bad[4] = 2;
  EXPECT_EQ(LoadBytes(bad).code(), absl::StatusCode::kUnimplemented);
}

TEST_F(CorruptCheckpointTest, MismatchedSpecOrTooSmallTableIsFailedPrecondition) {
  absl::Status s = LoadBytes(bytes_, Options(8, 2, 4));
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(), HasSubstr("spec (length 2, width 3) differs"));
  s = LoadBytes(bytes_, Options(4));
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(), HasSubstr("holds 5 sequences, more than the table's max_size (4)"));
}

TEST_F(CorruptCheckpointTest, MissingFileIsNotFound) {
  EXPECT_EQ(Table::Load(dir_.file("absent"), Options(8)).status().code(),
            absl::StatusCode::kNotFound);
}

TEST_F(CorruptCheckpointTest, ArbitraryBytesNeverCrash) {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 300; ++trial) {
    std::string bad = bytes_;
    // Keep the header (so the parser gets past the magic) and scramble a few bytes, with
    // and without a recomputed size field.
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int f = 0; f < flips; ++f)
      bad[4 + rng() % (bad.size() - 4)] ^= static_cast<char>(1 + rng() % 255);
    if (trial % 3 == 0) bad.resize(rng() % bad.size());
    EXPECT_FALSE(LoadBytes(bad).ok());
  }
}

}  // namespace
}  // namespace rpl::replay
