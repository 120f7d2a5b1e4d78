// Gathers consecutive step rows of one stream (one vehicle) into fixed-length sequences for
// the replay table. Consecutive sequences overlap by one step (the last step of one is the
// first of the next), so that every transition appears in exactly one sequence. Modelled on
// Reverb's / Acme's sequence adder. Not thread-safe: one adder per stream.
#ifndef RPL_REPLAY_SEQUENCE_ADDER_H_
#define RPL_REPLAY_SEQUENCE_ADDER_H_

#include <utility>
#include <vector>

#include "replay/sequence.h"

namespace rpl::replay {

class SequenceAdder {
 public:
  // `length` >= 2 steps per sequence, `width` >= 1 floats per step.
  SequenceAdder(int length, int width) : length_(length), width_(width) {}

  // Forgets the steps gathered so far (an episode ended, or the stream had a gap).
  void Clear() { steps_.clear(); }
  // Appends one step (`width` floats). When it completes a sequence, returns true and sets
  // `out`'s length, width and data (its key and source are left alone); the completed
  // sequence's last step stays as the first step of the next one.
  bool Add(const float* step, Sequence* out);
  // Steps gathered towards the next sequence.
  int pending_steps() const { return static_cast<int>(steps_.size()) / width_; }
  // The gathered steps' floats (pending_steps() rows), and their restoration from a snapshot
  // (`rows` holds a multiple of `width` floats, fewer than `length` rows).
  const std::vector<float>& pending() const { return steps_; }
  void Restore(std::vector<float> rows) { steps_ = std::move(rows); }

 private:
  int length_, width_;
  std::vector<float> steps_;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_SEQUENCE_ADDER_H_
