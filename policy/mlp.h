// A multilayer perceptron on Eigen with an exact, batched backward pass. Shared by the learner
// (training) and the vehicle actor (inference).
#ifndef RPL_POLICY_MLP_H_
#define RPL_POLICY_MLP_H_

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"

namespace rpl::policy {

// Activation of the hidden layers; the output layer is always linear.
enum class Activation : uint32_t {
  kRelu = 0,  // max(z, 0); derivative taken as 0 at z == 0.
  kElu = 1,   // z for z > 0, exp(z) - 1 otherwise (alpha = 1); smooth, for gradient checks.
  kTanh = 2,
};

// "relu", "elu", "tanh".
absl::string_view ActivationName(Activation activation);
// Inverse of ActivationName; InvalidArgument naming the value otherwise.
absl::StatusOr<Activation> ParseActivation(absl::string_view name);

enum class WeightInit {
  kGlorotUniform,  // U(-l, l), l = sqrt(6 / (fan_in + fan_out)).
  kHeUniform,      // U(-l, l), l = sqrt(6 / fan_in).
};

struct MlpOptions {
  // Activation of every hidden layer.
  Activation activation = Activation::kRelu;
  // Weight initialisation scheme; biases always start at zero.
  WeightInit init = WeightInit::kGlorotUniform;
  // Seed of the std::mt19937_64 that draws the weights. Same seed, same sizes and same scheme
  // give bit-identical parameters on every platform.
  uint64_t seed = 0;
  // Sets the last layer's weights (and bias) to zero, so the network outputs exactly 0 for any
  // input (a residual policy that starts as the identity correction).
  bool zero_last_layer = false;
};

// Upper bounds that Create() and the weight-file reader enforce.
inline constexpr int kMaxMlpLayers = 64;                   // entries of layer_sizes
inline constexpr int64_t kMaxMlpParameters = 100'000'000;  // total weights and biases
inline constexpr int64_t kMaxMlpLayerSize = 100'000'000;   // units in one layer

// Checks `layer_sizes` against the limits above: at least two entries (input and output),
// each >= 1, total parameters <= kMaxMlpParameters. Returns the parameter count.
absl::StatusOr<int64_t> ValidateLayerSizes(absl::Span<const int64_t> layer_sizes);

// A fully connected network layer_sizes[0] -> ... -> layer_sizes.back(). Layer l (0-based,
// num_layers() of them) computes z_l = W_l a_l + b_l with W_l of shape
// layer_sizes[l + 1] x layer_sizes[l]; hidden layers apply the activation, the last is linear.
//
// Batches are column-major: an input is a matrix of input_size() rows and B columns, one
// sample per column, and so is the output (output_size() x B).
//
// Training use: ZeroGradients(); Forward(x) (caches activations); Backward(dloss/doutput)
// (accumulates dloss/dparameters and returns dloss/dinput); then an optimiser reads
// Gradients() and writes SetParameters().
//
// Thread safety: const methods (Predict, accessors) may run concurrently; Forward, Backward
// and the mutators need exclusive access. Copyable and movable (a copy includes the cache and
// the gradients).
template <typename Scalar>
class MlpT {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;  // column-major
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  // Builds and initialises a network; InvalidArgument if ValidateLayerSizes rejects the sizes.
  static absl::StatusOr<MlpT> Create(const std::vector<int64_t>& layer_sizes,
                                     const MlpOptions& options = MlpOptions());

  // An empty network (no layers, no parameters); assign a created one before use.
  MlpT() = default;

  // Architecture.
  const std::vector<int64_t>& layer_sizes() const { return layer_sizes_; }
  Activation activation() const { return activation_; }
  int num_layers() const { return static_cast<int>(weights_.size()); }
  int64_t input_size() const { return layer_sizes_.empty() ? 0 : layer_sizes_.front(); }
  int64_t output_size() const { return layer_sizes_.empty() ? 0 : layer_sizes_.back(); }
  int64_t num_parameters() const { return num_parameters_; }
  // True if `other` has the same layer sizes and activation.
  bool SameArchitecture(const MlpT& other) const {
    return layer_sizes_ == other.layer_sizes_ && activation_ == other.activation_;
  }
  // E.g. "[5, 7, 3] elu".
  std::string ArchitectureString() const;

  // Inference without touching the cache: returns the output for `input`
  // (input_size() x B). Aborts if input.rows() != input_size().
  Matrix Predict(const Eigen::Ref<const Matrix>& input) const;
  // Predict into caller-owned buffers: the output lands in *output (output_size() x B), and
  // *scratch holds the hidden layers. Both keep their storage between calls, so repeated calls
  // with the same batch size allocate nothing (fresh memory costs page faults). Same result as
  // Predict. Aborts like Predict; output and scratch must be distinct.
  void PredictInto(const Eigen::Ref<const Matrix>& input, Matrix* output, Matrix* scratch) const;

  // Training forward pass: computes the output and caches every layer's input and
  // pre-activation for Backward. The returned reference is valid until the next Forward.
  // Aborts if input.rows() != input_size().
  const Matrix& Forward(const Eigen::Ref<const Matrix>& input);

  // Exact backward pass through the last Forward: given dloss/doutput (output_size() x B, same
  // B as the Forward), ADDS dloss/dW and dloss/db of every layer to the gradients and returns
  // dloss/dinput (input_size() x B). Aborts on a shape mismatch or without a prior Forward.
  Matrix Backward(const Eigen::Ref<const Matrix>& grad_output);

  // Sets all gradients to zero.
  void ZeroGradients();

  // Per-layer parameters and gradients, l in [0, num_layers()).
  const Matrix& weights(int l) const { return weights_[l]; }
  const Vector& biases(int l) const { return biases_[l]; }
  Matrix& mutable_weights(int l) { return weights_[l]; }
  Vector& mutable_biases(int l) { return biases_[l]; }
  const Matrix& weight_gradients(int l) const { return grad_weights_[l]; }
  const Vector& bias_gradients(int l) const { return grad_biases_[l]; }
  // Pre-activation z_l cached by the last Forward (layer_sizes[l + 1] x B).
  const Matrix& cached_pre_activation(int l) const { return pre_[l]; }

  // Flat views. The layout is, for l = 0 .. num_layers() - 1: W_l in column-major order, then
  // b_l. Gradients() uses the same layout.
  std::vector<Scalar> Parameters() const;
  void GetParameters(std::vector<Scalar>* out) const;
  std::vector<Scalar> Gradients() const;
  void GetGradients(std::vector<Scalar>* out) const;
  // InvalidArgument if values.size() != num_parameters().
  absl::Status SetParameters(absl::Span<const Scalar> values);

  // Target networks. Both return InvalidArgument (and change nothing) if `other` has a
  // different architecture. CopyFrom copies the parameters only (not cache or gradients).
  absl::Status CopyFrom(const MlpT& other);
  // Polyak averaging: theta <- (1 - tau) * theta + tau * theta_other, tau in [0, 1]
  // (InvalidArgument otherwise).
  absl::Status SoftUpdate(const MlpT& other, double tau);

 private:
  void Allocate();
  void Initialise(const MlpOptions& options);
  // act(z), in place on `z`.
  void Activate(Matrix& z) const;
  // act(z + bias) per column, in place on `z`.
  void AddBiasAndActivate(const Vector& bias, Matrix& z) const;
  // Backward through layer l given g = dloss/dz_l: adds to its gradients and writes
  // dloss/dz_{l-1} (dloss/dinput for l = 0) into *g_in.
  void BackwardLayer(int l, const Eigen::Ref<const Matrix>& g, Matrix* g_in);

  std::vector<int64_t> layer_sizes_;
  Activation activation_ = Activation::kRelu;
  int64_t num_parameters_ = 0;
  std::vector<Matrix> weights_;       // weights_[l]: layer_sizes_[l+1] x layer_sizes_[l]
  std::vector<Vector> biases_;        // biases_[l]: layer_sizes_[l+1]
  std::vector<Matrix> grad_weights_;  // same shapes as weights_
  std::vector<Vector> grad_biases_;   // same shapes as biases_
  // Cache of the last Forward: inputs_[l] is the input of layer l (inputs_[0] the network
  // input), pre_[l] its pre-activation; pre_.back() is the output.
  std::vector<Matrix> inputs_;
  std::vector<Matrix> pre_;
  // Backward's buffers, kept between calls: dloss/dz of the hidden layers (in turn) and
  // dloss/dinput.
  Matrix grad_z_, grad_in_, grad_input_;
  // BackwardLayer's W_l^T and zero bias for the dense kernel.
  Matrix transposed_;
  Vector zeros_;
};

extern template class MlpT<float>;
extern template class MlpT<double>;

// float for training and inference speed; MlpT<double> for gradient checks.
using Mlp = MlpT<float>;

}  // namespace rpl::policy

#endif  // RPL_POLICY_MLP_H_
