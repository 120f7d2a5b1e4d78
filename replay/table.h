// The replay table: a bounded store of fixed-shape float sequences that actors insert and a
// learner samples, uniformly at random with replacement, under a rate limiter that keeps the
// ratio of samples to inserts near a target. Modelled on Reverb's Table; knows nothing of what
// the numbers mean. Checkpoints to a versioned, checksummed binary file (layout in
// replay/README.md).
#ifndef RPL_REPLAY_TABLE_H_
#define RPL_REPLAY_TABLE_H_

#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "replay/rate_limiter.h"
#include "replay/selectors.h"
#include "replay/sequence.h"

namespace rpl::replay {

inline constexpr char kCheckpointMagic[4] = {'R', 'P', 'L', 'R'};
inline constexpr uint32_t kCheckpointFormatVersion = 1;

struct TableOptions {
  // Most sequences held; inserting into a full table evicts the oldest. >= 1 and
  // >= rate_limiter.min_size_to_sample. Default 1'000'000.
  int64_t max_size = 1'000'000;
  // Shape of every sequence; no default (both fields must be set, >= 1).
  SequenceSpec spec;
  // When inserts and samples may proceed; see RateLimiter. Default: no ratio, sample from 1.
  RateLimiterOptions rate_limiter;
  // Seed of the std::mt19937_64 that draws samples. Same seed, same calls in the same order
  // (single-threaded) give the same samples on every platform. Default 0.
  uint64_t seed = 0;

  // InvalidArgument naming the first bad field and its value, e.g.
  // "max_size (0) has to be >= 1".
  absl::Status Validate() const;
};

// Counts for metrics, read together under the table's lock.
struct TableInfo {
  int64_t size = 0;               // sequences held now
  int64_t max_size = 0;           // TableOptions::max_size
  int64_t inserts = 0;            // sequences inserted since creation (restored by Load)
  int64_t samples = 0;            // sequences handed out by Sample (a batch of n counts n)
  int64_t evictions = 0;          // sequences removed to make room
  int64_t waiting_inserters = 0;  // Insert calls blocked by the rate limiter right now
  int64_t waiting_samplers = 0;   // Sample calls blocked by the rate limiter right now
  bool closed = false;
};

// Thread-safe: every method may be called concurrently from any number of threads without
// external synchronization. A blocked Insert is woken by other threads' samples (which is what
// can unblock it) and a blocked Sample by their inserts; Close() wakes both.
class Table {
 public:
  // InvalidArgument if options.Validate() fails.
  static absl::StatusOr<std::unique_ptr<Table>> Create(const TableOptions& options);

  // Reads a checkpoint written by Save() into a new table with `options` (whose spec must
  // match the file's; the rate limiter and seed may differ). The counters, keys and sequences
  // are restored; the random generator restarts from options.seed. Never crashes on arbitrary
  // bytes. Errors: InvalidArgument (bad options); NotFound (cannot open); DataLoss naming what
  // is wrong and where: wrong magic, truncated / size mismatch, checksum mismatch, malformed
  // content (non-finite value, keys out of order, ...); Unimplemented (format version != 1);
  // FailedPrecondition: the file's spec differs from options.spec, or it holds more than
  // options.max_size sequences. Every message starts with the path.
  static absl::StatusOr<std::unique_ptr<Table>> Load(const std::string& path,
                                                     const TableOptions& options);

  Table(const Table&) = delete;
  Table& operator=(const Table&) = delete;
  // Closes the table. No call may be in progress or start (the usual rule for destruction).
  ~Table();

  // Stores `sequence` (its key is assigned by the table), evicting the oldest sequence if the
  // table is full. Waits up to `timeout` (absl::InfiniteDuration() for ever; <= 0: no wait)
  // while the rate limiter blocks inserts. Errors, with nothing stored changed:
  // InvalidArgument (ValidateSequence fails), DeadlineExceeded (still blocked at the timeout),
  // Cancelled (Close() while waiting), FailedPrecondition (already closed).
  absl::Status Insert(Sequence sequence, absl::Duration timeout);
  // As Insert, but never waits: ResourceExhausted if the rate limiter blocks the insert.
  absl::Status TryInsert(Sequence sequence);
  // As Insert, but the rate limiter never holds it back (the insert still counts): for
  // experience admitted earlier, replayed from the durability log at recovery or finished
  // while the ingest stops. Errors: InvalidArgument, FailedPrecondition as Insert.
  absl::Status InsertUnlimited(Sequence sequence);

  // Returns `n` sequences (copies) drawn uniformly at random with replacement, waiting up to
  // `timeout` until the rate limiter allows n samples at once. Errors: InvalidArgument (n < 1,
  // or n larger than the rate limiter can ever allow at once: see
  // RateLimiter::CheckSampleBatch), DeadlineExceeded, Cancelled, FailedPrecondition as Insert.
  absl::StatusOr<std::vector<Sequence>> Sample(int n, absl::Duration timeout);
  // As Sample, but never waits: ResourceExhausted if the rate limiter blocks the sample.
  absl::StatusOr<std::vector<Sequence>> TrySample(int n);

  // Wakes every blocked Insert and Sample (they return Cancelled) and makes later calls fail
  // with FailedPrecondition. Idempotent. Info(), Save() and the counters still work.
  void Close();

  int64_t size() const;
  int64_t inserts() const;
  int64_t samples() const;
  TableInfo Info() const;
  const TableOptions& options() const { return options_; }

  // Writes a consistent snapshot (spec, counters, every sequence oldest first) to `path`
  // atomically: to a temporary file beside it, fsync'ed, then renamed over `path`. On failure
  // `path` is unchanged and the temporary file removed; the error (Internal, or NotFound for a
  // missing directory) names the path. Other calls may proceed while the file is written.
  absl::Status Save(const std::string& path) const;

 private:
  explicit Table(const TableOptions& options);

  absl::Status InsertImpl(Sequence sequence, absl::Duration timeout, bool wait,
                          bool limit = true);
  absl::StatusOr<std::vector<Sequence>> SampleImpl(int n, absl::Duration timeout, bool wait);
  // Waits on `cv` until `ready()` or the timeout; true if ready() held at the end.
  template <typename Predicate>
  static bool WaitFor(std::unique_lock<std::mutex>& lock, std::condition_variable& cv,
                      absl::Duration timeout, Predicate ready);
  // Stores `item` (its key already set); evicts first if full.
  void StoreLocked(std::shared_ptr<Sequence> item) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const TableOptions options_;
  // std::mutex rather than absl::Mutex so that ThreadSanitizer sees the locking.
  mutable std::mutex mu_;
  std::condition_variable insert_allowed_;  // notified by samples and Close()
  std::condition_variable sample_allowed_;  // notified by inserts and Close()
  // Keys increase with insertion, so this map is also oldest-first.
  std::map<uint64_t, std::shared_ptr<const Sequence>> items_ ABSL_GUARDED_BY(mu_);
  UniformSelector sampler_ ABSL_GUARDED_BY(mu_);
  FifoSelector remover_ ABSL_GUARDED_BY(mu_);
  RateLimiter rate_limiter_ ABSL_GUARDED_BY(mu_);
  std::mt19937_64 rng_ ABSL_GUARDED_BY(mu_);
  uint64_t next_key_ ABSL_GUARDED_BY(mu_) = 1;
  int64_t evictions_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t waiting_inserters_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t waiting_samplers_ ABSL_GUARDED_BY(mu_) = 0;
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_TABLE_H_
