// The unit of data the replay table stores: a fixed-shape block of float32 numbers (a number of
// steps, each a fixed number of floats) with a little metadata. The table knows nothing of what
// the numbers mean.
#ifndef RPL_REPLAY_SEQUENCE_H_
#define RPL_REPLAY_SEQUENCE_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"

namespace rpl::replay {

// Upper bounds that the table and the checkpoint reader enforce.
inline constexpr int64_t kMaxSequenceFloats = int64_t{1} << 24;  // length * width
inline constexpr size_t kMaxSourceBytes = 1024;                  // Sequence::source

// The shape every sequence of a table has.
struct SequenceSpec {
  // Steps per sequence; >= 1.
  int length = 0;
  // Floats per step; >= 1. length * width <= kMaxSequenceFloats.
  int width = 0;

  // InvalidArgument naming the first bad field and its value, e.g.
  // "spec.length (0) has to be >= 1".
  absl::Status Validate() const;

  friend bool operator==(const SequenceSpec&, const SequenceSpec&) = default;
};

struct Sequence {
  // Assigned by the table on insert (any value passed in is overwritten): 1, 2, 3, ... in
  // insertion order, never reused. Sampled copies carry it.
  uint64_t key = 0;
  // Free-form provenance, e.g. the vehicle id; at most kMaxSourceBytes bytes.
  std::string source;
  // Steps; must equal the table's spec.length.
  int length = 0;
  // Floats per step; must equal the table's spec.width.
  int width = 0;
  // length * width finite floats, row-major by step: step t, column c is data[t * width + c].
  std::vector<float> data;

  float at(int step, int column) const { return data[static_cast<size_t>(step) * width + column]; }

  friend bool operator==(const Sequence&, const Sequence&) = default;
};

// OkStatus if `sequence` fits `spec`; otherwise InvalidArgument naming the problem: a length
// or width differing from the spec, data.size() != length * width, a source longer than
// kMaxSourceBytes, or the first non-finite value (by step and column).
absl::Status ValidateSequence(const Sequence& sequence, const SequenceSpec& spec);

}  // namespace rpl::replay

#endif  // RPL_REPLAY_SEQUENCE_H_
