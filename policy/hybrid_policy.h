// The hybrid action distribution of the residual and the from-scratch agents: a Gaussian over
// the (normalised) traction torque, with a tanh mean and a sigmoid standard deviation with a
// floor, and a 3-way categorical over the gear change {-1, 0, +1}, both read from one network
// output and treated as independent (Neunert et al. 2020). Sampling, log-probability and mode
// are used by the vehicles; the MPO M-step loss and its gradient by the learner.
//
// All functions are pure; batches are column-major (one state per column).
#ifndef RPL_POLICY_HYBRID_POLICY_H_
#define RPL_POLICY_HYBRID_POLICY_H_

#include <cstdint>
#include <string>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rpl::policy {

// Rows of the network output per state: raw mean, raw std, logits of u = -1, 0, +1.
inline constexpr int kHeadSize = 5;
inline constexpr int kNumGearActions = 3;  // index = gear change + 1

// What the RPL agent's gear output means (policy/controller.h MixAction):
//   kSummed  the paper's residual: u_g = clamp(u_g,s + u_g,r, -1, 1). Two residuals can do the
//            same thing and one is unreachable ("biased toward the source gear policy").
//   kPrior   bias-free: the output is the applied gear change itself, its logits the network's
//            plus source_gear_logit (kappa) on the source's change. RL is kappa = 0; the
//            learner anchors the gear E-step to that prior (learner/mpo_learner.h).
enum class GearHead { kSummed, kPrior };
const char* GearHeadName(GearHead head);  // "summed", "prior"
// InvalidArgument naming the value and the choices for anything else.
absl::StatusOr<GearHead> ParseGearHead(const std::string& name);

struct HybridPolicyOptions {
  // std = min_std + (max_std - min_std) * sigmoid(raw_std), in normalised torque units.
  double min_std = 0.01;
  double max_std = 1.0;
  GearHead gear_head = GearHead::kPrior;
  double source_gear_logit = 3.0;  // kappa, kPrior only: p(source's change) = 0.91 at start
  absl::Status Validate() const;
};

// kPrior: adds kappa to the logit of each column's source gear index (`source_index[i]` in
// 0..2, policy/controller.h SourceGearIndex) of raw network outputs (kHeadSize x B). Nothing
// for kSummed.
void AddSourceGearPrior(const HybridPolicyOptions& options, const int* source_index,
                        Eigen::Ref<Eigen::MatrixXd> raw);

// A batch of B factorised distributions.
struct HybridDistribution {
  Eigen::ArrayXd mean;        // B, in (-1, 1)
  Eigen::ArrayXd std;         // B, in (min_std, max_std)
  Eigen::ArrayXXd log_probs;  // kNumGearActions x B, log softmax of the logits
  int size() const { return static_cast<int>(mean.size()); }
  // log N(torque; mean_i, std_i) + log p_i(gear).
  double LogProb(int i, double torque, int gear) const;
};

// From network outputs (kHeadSize x B).
HybridDistribution MakeDistribution(const Eigen::Ref<const Eigen::MatrixXd>& raw,
                                    const HybridPolicyOptions& options);

struct HybridAction {
  double torque = 0.0;  // normalised; unbounded sample (clip it before applying)
  int gear = 1;         // 0, 1, 2 = gear change -1, 0, +1
};

// A small, portable random source (splitmix64; normals by Box-Muller) so that a seed gives the
// same actions on every platform.
class PolicyRng {
 public:
  explicit PolicyRng(uint64_t seed) : state_(seed) {}
  uint64_t Next();
  double Uniform();  // [0, 1)
  double Normal();
  uint64_t state() const { return state_; }
  void set_state(uint64_t s) {
    state_ = s;
    has_spare_ = false;
  }

 private:
  uint64_t state_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

HybridAction Sample(const HybridDistribution& d, int i, PolicyRng& rng);
// The most probable action: the mean torque and the most probable gear change.
HybridAction Mode(const HybridDistribution& d, int i);

}  // namespace rpl::policy

#endif  // RPL_POLICY_HYBRID_POLICY_H_
