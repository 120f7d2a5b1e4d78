#include "replay/sequence_adder.h"

namespace rpl::replay {

bool SequenceAdder::Add(const float* step, Sequence* out) {
  steps_.insert(steps_.end(), step, step + width_);
  if (static_cast<int>(steps_.size()) < length_ * width_) return false;
  out->length = length_;
  out->width = width_;
  out->data = steps_;
  steps_.erase(steps_.begin(), steps_.end() - width_);
  return true;
}

}  // namespace rpl::replay
