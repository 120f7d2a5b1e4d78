// The Adam optimiser over a flat parameter vector, and clipping by global gradient norm.
#ifndef RPL_LEARNER_ADAM_H_
#define RPL_LEARNER_ADAM_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "policy/mlp.h"

namespace rpl::learner {

struct AdamOptions {
  // Step size alpha; > 0.
  double learning_rate = 1e-4;
  // Decay of the first-moment (mean) estimate; in [0, 1).
  double beta1 = 0.9;
  // Decay of the second-moment (uncentred variance) estimate; in [0, 1).
  double beta2 = 0.999;
  // Added to sqrt(v_hat) in the denominator; > 0.
  double epsilon = 1e-8;

  // InvalidArgument naming the first bad field and its value.
  absl::Status Validate() const;
};

// Everything Adam needs to resume exactly: save it with a checkpoint.
template <typename Scalar>
struct AdamStateT {
  int64_t step = 0;       // updates applied so far
  std::vector<Scalar> m;  // first-moment estimate, one per parameter
  std::vector<Scalar> v;  // second-moment estimate, one per parameter
};

// Adam (Kingma & Ba 2015) with bias correction, the same update as PyTorch's torch.optim.Adam
// without weight decay. For step t = 1, 2, ...:
//   m <- beta1 m + (1 - beta1) g,   v <- beta2 v + (1 - beta2) g^2
//   theta <- theta - lr * (m / (1 - beta1^t)) / (sqrt(v / (1 - beta2^t)) + epsilon)
// Not thread-safe.
template <typename Scalar>
class AdamT {
 public:
  // InvalidArgument if options.Validate() fails or num_parameters < 0.
  static absl::StatusOr<AdamT> Create(int64_t num_parameters,
                                      const AdamOptions& options = AdamOptions());

  // One update of `params` with gradient `grads` (both num_parameters() long). Returns
  // InvalidArgument, changing nothing, on a size mismatch or a non-finite gradient.
  absl::Status Step(absl::Span<Scalar> params, absl::Span<const Scalar> grads);
  // Same, on a network's parameters with its accumulated gradients (or with `grads`, e.g.
  // after ClipByGlobalNorm).
  absl::Status Step(policy::MlpT<Scalar>* net);
  absl::Status Step(policy::MlpT<Scalar>* net, absl::Span<const Scalar> grads);

  const AdamOptions& options() const { return options_; }
  // For schedules; takes effect at the next Step. No validation beyond the caller's.
  void set_learning_rate(double learning_rate) { options_.learning_rate = learning_rate; }
  int64_t num_parameters() const { return static_cast<int64_t>(m_.size()); }
  int64_t step_count() const { return step_; }

  AdamStateT<Scalar> ExportState() const { return {step_, m_, v_}; }
  // Replaces the state. InvalidArgument, changing nothing, if the vectors are not
  // num_parameters() long, step < 0, or an entry is non-finite (or v is negative).
  absl::Status ImportState(AdamStateT<Scalar> state);

 private:
  AdamT(int64_t num_parameters, const AdamOptions& options)
      : options_(options), m_(num_parameters, Scalar(0)), v_(num_parameters, Scalar(0)) {}

  AdamOptions options_;
  int64_t step_ = 0;
  std::vector<Scalar> m_;
  std::vector<Scalar> v_;
  std::vector<Scalar> scratch_params_;  // for Step(net)
  std::vector<Scalar> scratch_grads_;
};

extern template class AdamT<float>;
extern template class AdamT<double>;
using Adam = AdamT<float>;
using AdamState = AdamStateT<float>;

// Scales `grads` in place so that their Euclidean norm is at most `max_norm`, and returns the
// norm before clipping (accumulated in double). Gradients already within the bound are left
// untouched. max_norm <= 0 disables clipping (the norm is still returned). A non-finite norm
// leaves the gradients untouched: check the returned value.
template <typename Scalar>
double ClipByGlobalNorm(absl::Span<Scalar> grads, double max_norm);
double ClipByGlobalNorm(std::vector<float>& grads, double max_norm);
double ClipByGlobalNorm(std::vector<double>& grads, double max_norm);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_ADAM_H_
