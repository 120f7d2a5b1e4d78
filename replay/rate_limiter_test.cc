#include "replay/rate_limiter.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

using ::testing::HasSubstr;

RateLimiterOptions Ratio(double spi, int64_t min_size, double buffer) {
  RateLimiterOptions options;
  options.samples_per_insert = spi;
  options.min_size_to_sample = min_size;
  options.error_buffer = buffer;
  return options;
}

TEST(RateLimiterOptionsTest, DefaultsAreValid) {
  EXPECT_TRUE(RateLimiterOptions().Validate().ok());
}

TEST(RateLimiterOptionsTest, ErrorsNameTheFieldAndItsValue) {
  absl::Status s = Ratio(0, 0, 0).Validate();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("min_size_to_sample (0) has to be >= 1"));
  EXPECT_THAT(Ratio(2, 1, 1).Validate().message(),
              HasSubstr("error_buffer (1) has to be >= max(1, samples_per_insert) = 2"));
  EXPECT_THAT(Ratio(0, 1, -1).Validate().message(), HasSubstr("error_buffer (-1)"));
  EXPECT_THAT(Ratio(std::numeric_limits<double>::infinity(), 1, 1).Validate().message(),
              HasSubstr("samples_per_insert (inf) has to be finite"));
  EXPECT_TRUE(Ratio(0.5, 1, 1).Validate().ok());
}

TEST(RateLimiterTest, BlocksSamplesUntilMinSizeReached) {
  RateLimiter limiter(Ratio(0, 3, 0));
  EXPECT_FALSE(limiter.CanSample(0, 1));
  EXPECT_FALSE(limiter.CanSample(2, 1));
  EXPECT_TRUE(limiter.CanSample(3, 1));
  EXPECT_TRUE(limiter.CanSample(3, 1000));
}

TEST(RateLimiterTest, WithoutARatioNeverBlocksInserts) {
  RateLimiter limiter(Ratio(0, 1, 0));
  limiter.RecordInsert(1'000'000);
  EXPECT_TRUE(limiter.CanInsert(1'000'000, 1));
  EXPECT_TRUE(limiter.CheckSampleBatch(100'000).ok());
}

TEST(RateLimiterTest, KeepsSamplesWithinErrorBufferOfInsertsTimesSamplesPerInsert) {
  // spi 2, buffer 4: after 10 inserts, samples may reach 10 * 2 + 4 = 24 and no more.
  RateLimiter limiter(Ratio(2, 1, 4));
  limiter.RecordInsert(10);
  int64_t allowed = 0;
  while (limiter.CanSample(10, 1)) {
    limiter.RecordSample(1);
    ++allowed;
  }
  EXPECT_EQ(allowed, 24);
  // 11 * 2 - 24 = -2 <= 4: inserting is allowed again, and unlocks two more samples.
  EXPECT_TRUE(limiter.CanInsert(10, 1));
  limiter.RecordInsert(1);
  EXPECT_TRUE(limiter.CanSample(10, 2));
  EXPECT_FALSE(limiter.CanSample(10, 3));
}

TEST(RateLimiterTest, BlocksInsertsWhenSamplesFallBehindByMoreThanTheBuffer) {
  RateLimiter limiter(Ratio(2, 1, 4));
  EXPECT_TRUE(limiter.CanInsert(0, 1));
  limiter.RecordInsert(1);
  EXPECT_TRUE(limiter.CanInsert(1, 1));  // 2 * 2 - 0 = 4 <= 4
  limiter.RecordInsert(1);
  EXPECT_FALSE(limiter.CanInsert(2, 1));  // 3 * 2 - 0 = 6 > 4
  limiter.RecordSample(2);
  EXPECT_TRUE(limiter.CanInsert(2, 1));  // 6 - 2 = 4
}

TEST(RateLimiterTest, IgnoresTheRatioForInsertsBeforeMinSize) {
  RateLimiter limiter(Ratio(1, 100, 1));
  limiter.RecordInsert(99);
  EXPECT_TRUE(limiter.CanInsert(99, 1));
  EXPECT_FALSE(limiter.CanInsert(100, 1));
  // The warm-up inserts count for the samplers: 100 - 101 >= -1.
  limiter.RecordInsert(1);
  EXPECT_TRUE(limiter.CanSample(100, 101));
  EXPECT_FALSE(limiter.CanSample(100, 102));
}

TEST(RateLimiterTest, RejectsSampleBatchesTheBufferCanNeverGuarantee) {
  RateLimiter limiter(Ratio(2, 1, 4));
  EXPECT_TRUE(limiter.CheckSampleBatch(6).ok());  // 2 * 4 - 2
  absl::Status s = limiter.CheckSampleBatch(7);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("n (7) has to be <= 2 * error_buffer - samples_per_insert"));
  EXPECT_THAT(limiter.CheckSampleBatch(0).message(), HasSubstr("n (0) has to be >= 1"));
}

TEST(RateLimiterTest, EitherAnInsertOrASampleCanAlwaysProceedOnceWarm) {
  // Exhaustive over a range of states with fractional and integral ratios.
  for (const auto& options : {Ratio(2, 1, 2), Ratio(0.5, 1, 1), Ratio(3, 5, 7)}) {
    const int64_t max_batch =
        static_cast<int64_t>(2 * options.error_buffer - options.samples_per_insert);
    for (int64_t inserts = 5; inserts < 40; ++inserts) {
      for (int64_t samples = 0; samples < 130; ++samples) {
        RateLimiter limiter(options);
        limiter.Restore(inserts, samples);
        const double diff = inserts * options.samples_per_insert - samples;
        if (diff > options.error_buffer || diff < -options.error_buffer) continue;  // off the band
        EXPECT_TRUE(limiter.CanInsert(10, 1) || limiter.CanSample(10, max_batch))
            << "inserts " << inserts << " samples " << samples;
      }
    }
  }
}

}  // namespace
}  // namespace rpl::replay
