#include "replay/selectors.h"

#include <limits>

#include "absl/strings/str_cat.h"

namespace rpl::replay {

uint64_t UniformIndex(std::mt19937_64* rng, uint64_t n) {
  // Reject the top partial block so that every residue is equally likely.
  const uint64_t max = std::numeric_limits<uint64_t>::max();
  const uint64_t limit = max - (max % n + 1) % n;  // [0, limit] holds a multiple of n values
  uint64_t x;
  do {
    x = (*rng)();
  } while (x > limit);
  return x % n;
}

absl::Status UniformSelector::Insert(uint64_t key) {
  if (!index_of_.emplace(key, keys_.size()).second) {
    return absl::AlreadyExistsError(absl::StrCat("key ", key, " is already in the selector"));
  }
  keys_.push_back(key);
  return absl::OkStatus();
}

absl::Status UniformSelector::Delete(uint64_t key) {
  auto it = index_of_.find(key);
  if (it == index_of_.end()) {
    return absl::NotFoundError(absl::StrCat("key ", key, " is not in the selector"));
  }
  const size_t pos = it->second;
  index_of_.erase(it);
  if (pos + 1 != keys_.size()) {
    keys_[pos] = keys_.back();
    index_of_[keys_[pos]] = pos;
  }
  keys_.pop_back();
  return absl::OkStatus();
}

absl::StatusOr<uint64_t> UniformSelector::Sample(std::mt19937_64* rng) {
  if (keys_.empty()) return absl::FailedPreconditionError("cannot sample from an empty selector");
  return keys_[UniformIndex(rng, keys_.size())];
}

void UniformSelector::Clear() {
  keys_.clear();
  index_of_.clear();
}

absl::Status FifoSelector::Insert(uint64_t key) {
  if (!order_of_.emplace(key, next_order_).second) {
    return absl::AlreadyExistsError(absl::StrCat("key ", key, " is already in the selector"));
  }
  by_order_.emplace(next_order_++, key);
  return absl::OkStatus();
}

absl::Status FifoSelector::Delete(uint64_t key) {
  auto it = order_of_.find(key);
  if (it == order_of_.end()) {
    return absl::NotFoundError(absl::StrCat("key ", key, " is not in the selector"));
  }
  by_order_.erase(it->second);
  order_of_.erase(it);
  return absl::OkStatus();
}

absl::StatusOr<uint64_t> FifoSelector::Sample(std::mt19937_64* rng) {
  if (by_order_.empty())
    return absl::FailedPreconditionError("cannot sample from an empty selector");
  return by_order_.begin()->second;
}

void FifoSelector::Clear() {
  by_order_.clear();
  order_of_.clear();
}

}  // namespace rpl::replay
