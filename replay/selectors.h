// Item selectors: strategies that pick a key among the keys of a table, behind one small
// interface, as Reverb's selectors/interface.h. The table uses a UniformSelector to sample and
// a FifoSelector to choose what to evict.
#ifndef RPL_REPLAY_SELECTORS_H_
#define RPL_REPLAY_SELECTORS_H_

#include <cstdint>
#include <map>
#include <random>
#include <unordered_map>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rpl::replay {

// A uniformly distributed integer in [0, n), n >= 1, by rejection from rng's 64-bit output:
// unlike std::uniform_int_distribution the result is the same with every standard library.
uint64_t UniformIndex(std::mt19937_64* rng, uint64_t n);

// Not thread-safe: the table calls selectors under its own mutex.
class ItemSelector {
 public:
  virtual ~ItemSelector() = default;

  // Adds `key`. AlreadyExists (changing nothing) if it is present.
  virtual absl::Status Insert(uint64_t key) = 0;
  // Removes `key`. NotFound (changing nothing) if it is absent.
  virtual absl::Status Delete(uint64_t key) = 0;
  // Picks a present key without removing it, drawing from `rng` if the strategy is random.
  // FailedPrecondition if there are no keys.
  virtual absl::StatusOr<uint64_t> Sample(std::mt19937_64* rng) = 0;
  // Removes every key.
  virtual void Clear() = 0;
  virtual int64_t size() const = 0;
};

// Every present key with probability 1 / size(). Insert, Delete and Sample are O(1) (average).
// Which key a given draw yields depends on the order of past Inserts and Deletes, so the
// sequence of picks is deterministic for a given seed and call order.
class UniformSelector : public ItemSelector {
 public:
  absl::Status Insert(uint64_t key) override;
  absl::Status Delete(uint64_t key) override;
  absl::StatusOr<uint64_t> Sample(std::mt19937_64* rng) override;
  void Clear() override;
  int64_t size() const override { return static_cast<int64_t>(keys_.size()); }

 private:
  std::vector<uint64_t> keys_;                     // dense, in no particular order
  std::unordered_map<uint64_t, size_t> index_of_;  // key -> position in keys_
};

// The oldest present key (the one inserted first); `rng` is unused. O(log size()).
class FifoSelector : public ItemSelector {
 public:
  absl::Status Insert(uint64_t key) override;
  absl::Status Delete(uint64_t key) override;
  absl::StatusOr<uint64_t> Sample(std::mt19937_64* rng) override;
  void Clear() override;
  int64_t size() const override { return static_cast<int64_t>(by_order_.size()); }

 private:
  uint64_t next_order_ = 0;
  std::map<uint64_t, uint64_t> by_order_;            // insertion order -> key
  std::unordered_map<uint64_t, uint64_t> order_of_;  // key -> insertion order
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_SELECTORS_H_
