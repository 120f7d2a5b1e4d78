// The rate limiter of a replay table: keeps the ratio of samples to inserts near a target, as
// Reverb's SampleToInsertRatio does, so that a fast learner cannot over-fit a few sequences and
// fast actors cannot flood the table with data nobody reads.
#ifndef RPL_REPLAY_RATE_LIMITER_H_
#define RPL_REPLAY_RATE_LIMITER_H_

#include <cstdint>

#include "absl/status/status.h"

namespace rpl::replay {

struct RateLimiterOptions {
  // Target number of sampled sequences per inserted sequence (a sequence sampled twice counts
  // twice). <= 0 disables the ratio: inserts are never blocked and samples are only blocked
  // until min_size_to_sample is reached. Finite. Default 0 (no limit).
  double samples_per_insert = 0.0;
  // Samples are blocked while the table holds fewer sequences than this; inserts are never
  // blocked by the ratio while it does. >= 1. Default 1.
  int64_t min_size_to_sample = 1;
  // Allowed deviation, in samples, of `samples` from `inserts * samples_per_insert`. Ignored
  // when samples_per_insert <= 0; otherwise >= max(1, samples_per_insert), so that at any
  // time either an insert or a sample of one sequence can proceed. Finite. Default 0.
  double error_buffer = 0.0;

  // InvalidArgument naming the first bad field and its value, e.g.
  // "min_size_to_sample (0) has to be >= 1".
  absl::Status Validate() const;
};

// Decides whether an insert or a sample may proceed, from the table's size and its running
// counts of inserted and sampled sequences. With spi = samples_per_insert > 0 and
//   diff = inserts * spi - samples,  min_diff = -error_buffer,  max_diff = +error_buffer:
//   CanInsert(size, n): size < min_size_to_sample || (inserts + n) * spi - samples <= max_diff
//   CanSample(size, n): size >= min_size_to_sample && inserts * spi - (samples + n) >= min_diff
// i.e. samples stays within inserts * spi +- error_buffer once the table is warm. Example with
// spi 2, error_buffer 4, min size 1: with no samples yet, the third insert blocks
// ((2 + 1) * 2 - 0 = 6 > 4); after 10 inserts at most 24 samples are allowed (20 - 24 >= -4).
// Unlike Reverb there is no min_size_to_sample * spi offset: the warm-up inserts count, so the
// first samplers may catch up on them in a burst.
// With spi <= 0: CanInsert is always true and CanSample(size, n) is size >= min_size_to_sample.
//
// Not thread-safe: the table calls it under its own mutex.
class RateLimiter {
 public:
  // `options` must have passed Validate().
  explicit RateLimiter(const RateLimiterOptions& options) : options_(options) {}

  bool CanInsert(int64_t size, int64_t n) const;
  bool CanSample(int64_t size, int64_t n) const;

  // InvalidArgument unless 1 <= n and, when the ratio is enforced,
  // n <= 2 * error_buffer - samples_per_insert: a bigger batch cannot be guaranteed to ever
  // become available once the warm-up surplus is spent, so waiting for it could hang.
  absl::Status CheckSampleBatch(int64_t n) const;

  void RecordInsert(int64_t n) { inserts_ += n; }
  void RecordSample(int64_t n) { samples_ += n; }
  // Restores the counts from a checkpoint.
  void Restore(int64_t inserts, int64_t samples) {
    inserts_ = inserts;
    samples_ = samples;
  }

  int64_t inserts() const { return inserts_; }
  int64_t samples() const { return samples_; }
  bool limits_ratio() const { return options_.samples_per_insert > 0; }
  const RateLimiterOptions& options() const { return options_; }

 private:
  RateLimiterOptions options_;
  int64_t inserts_ = 0;
  int64_t samples_ = 0;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_RATE_LIMITER_H_
