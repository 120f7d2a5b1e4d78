#include "replay/rate_limiter.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace rpl::replay {

absl::Status RateLimiterOptions::Validate() const {
  if (!std::isfinite(samples_per_insert)) {
    return absl::InvalidArgumentError(
        absl::StrCat("samples_per_insert (", samples_per_insert, ") has to be finite"));
  }
  if (min_size_to_sample < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("min_size_to_sample (", min_size_to_sample, ") has to be >= 1"));
  }
  if (!std::isfinite(error_buffer) || error_buffer < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("error_buffer (", error_buffer, ") has to be finite and >= 0"));
  }
  if (samples_per_insert > 0) {
    const double min_buffer = std::max(1.0, samples_per_insert);
    if (error_buffer < min_buffer) {
      return absl::InvalidArgumentError(absl::StrCat(
          "error_buffer (", error_buffer, ") has to be >= max(1, samples_per_insert) = ",
          min_buffer, " when samples_per_insert (", samples_per_insert, ") > 0"));
    }
  }
  return absl::OkStatus();
}

bool RateLimiter::CanInsert(int64_t size, int64_t n) const {
  if (!limits_ratio() || size < options_.min_size_to_sample) return true;
  const double diff = static_cast<double>(inserts_ + n) * options_.samples_per_insert -
                      static_cast<double>(samples_);
  return diff <= options_.error_buffer;
}

bool RateLimiter::CanSample(int64_t size, int64_t n) const {
  if (size < options_.min_size_to_sample) return false;
  if (!limits_ratio()) return true;
  const double diff = static_cast<double>(inserts_) * options_.samples_per_insert -
                      static_cast<double>(samples_ + n);
  return diff >= -options_.error_buffer;
}

absl::Status RateLimiter::CheckSampleBatch(int64_t n) const {
  if (n < 1) return absl::InvalidArgumentError(absl::StrCat("n (", n, ") has to be >= 1"));
  if (limits_ratio()) {
    const double max_batch = 2 * options_.error_buffer - options_.samples_per_insert;
    if (static_cast<double>(n) > max_batch) {
      return absl::InvalidArgumentError(absl::StrCat(
          "n (", n, ") has to be <= 2 * error_buffer - samples_per_insert = ", max_batch,
          " (error_buffer ", options_.error_buffer, ", samples_per_insert ",
          options_.samples_per_insert,
          "): a bigger batch may never be allowed; raise error_buffer"));
    }
  }
  return absl::OkStatus();
}

}  // namespace rpl::replay
