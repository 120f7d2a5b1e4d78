// The row layout of one experience step in the replay table, shared by every producer of
// experience (the in-process training loop, the DDS ingest) and by the learner that reads it.
// The table itself knows nothing of this: it stores rows of `width()` floats.
//
// A row: the observation (obs_size floats), then the agent's normalised torque action, its gear
// index (0..2, as a float), the reward, the discount and the behaviour log-probability of the
// stored action. The final state of an episode is stored as a row with its observation, zero
// action, reward and log-probability, gear index 1 and the usual discount (for bootstrapping).
#ifndef RPL_REPLAY_STEP_LAYOUT_H_
#define RPL_REPLAY_STEP_LAYOUT_H_

#include <algorithm>

namespace rpl::replay {

struct StepLayout {
  int obs_size = 0;
  int width() const { return obs_size + 5; }
  int torque() const { return obs_size; }
  int gear() const { return obs_size + 1; }
  int reward() const { return obs_size + 2; }
  int discount() const { return obs_size + 3; }
  int log_prob() const { return obs_size + 4; }
};

// Writes one step's row (layout.width() floats) to `row`; `obs` holds layout.obs_size floats.
template <typename Obs>
void EncodeStep(const StepLayout& layout, const Obs* obs, double torque, int gear, double reward,
                double discount, double log_prob, float* row) {
  for (int i = 0; i < layout.obs_size; ++i) row[i] = static_cast<float>(obs[i]);
  row[layout.torque()] = static_cast<float>(torque);
  row[layout.gear()] = static_cast<float>(gear);
  row[layout.reward()] = static_cast<float>(reward);
  row[layout.discount()] = static_cast<float>(discount);
  row[layout.log_prob()] = static_cast<float>(log_prob);
}

// Writes the row of an episode's final state: the observation, gear index 1, the discount, the
// other fields zero.
template <typename Obs>
void EncodeFinalStep(const StepLayout& layout, const Obs* obs, double discount, float* row) {
  EncodeStep(layout, obs, 0.0, 1, 0.0, discount, 0.0, row);
}

}  // namespace rpl::replay

#endif  // RPL_REPLAY_STEP_LAYOUT_H_
