#include "replay/sequence.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace rpl::replay {

absl::Status SequenceSpec::Validate() const {
  if (length < 1) {
    return absl::InvalidArgumentError(absl::StrCat("spec.length (", length, ") has to be >= 1"));
  }
  if (width < 1) {
    return absl::InvalidArgumentError(absl::StrCat("spec.width (", width, ") has to be >= 1"));
  }
  if (int64_t{length} * width > kMaxSequenceFloats) {
    return absl::InvalidArgumentError(absl::StrCat("spec.length * spec.width (", length, " * ",
                                                   width, ") has to be <= ", kMaxSequenceFloats));
  }
  return absl::OkStatus();
}

absl::Status ValidateSequence(const Sequence& sequence, const SequenceSpec& spec) {
  if (sequence.length != spec.length || sequence.width != spec.width) {
    return absl::InvalidArgumentError(absl::StrCat(
        "sequence shape (length ", sequence.length, ", width ", sequence.width,
        ") differs from the table's spec (length ", spec.length, ", width ", spec.width, ")"));
  }
  const size_t expected = static_cast<size_t>(spec.length) * static_cast<size_t>(spec.width);
  if (sequence.data.size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrCat("sequence data holds ", sequence.data.size(),
                     " floats, expected length * width = ", expected));
  }
  if (sequence.source.size() > kMaxSourceBytes) {
    return absl::InvalidArgumentError(absl::StrCat("sequence source is ", sequence.source.size(),
                                                   " bytes, more than the limit of ",
                                                   kMaxSourceBytes));
  }
  for (size_t i = 0; i < expected; ++i) {
    if (!std::isfinite(sequence.data[i])) {
      return absl::InvalidArgumentError(absl::StrCat("sequence data at step ", i / spec.width,
                                                     ", column ", i % spec.width,
                                                     " is not finite (", sequence.data[i], ")"));
    }
  }
  return absl::OkStatus();
}

}  // namespace rpl::replay
