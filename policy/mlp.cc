#include "policy/mlp.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <type_traits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "policy/dense_kernel.h"

namespace rpl::policy {
namespace {

// Programming errors (wrong batch shapes) end the process with a message: continuing would
// read out of bounds in a Release build, where Eigen's own checks are compiled out.
[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "rpl::policy::Mlp: %s\n", message.c_str());
  std::abort();
}

// Uniform in [0, 1) from the top 53 bits: unlike std::uniform_real_distribution, the same on
// every standard library.
double Uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

}  // namespace

absl::string_view ActivationName(Activation activation) {
  switch (activation) {
    case Activation::kRelu:
      return "relu";
    case Activation::kElu:
      return "elu";
    case Activation::kTanh:
      return "tanh";
  }
  return "unknown";
}

absl::StatusOr<Activation> ParseActivation(absl::string_view name) {
  for (Activation a : {Activation::kRelu, Activation::kElu, Activation::kTanh}) {
    if (name == ActivationName(a)) return a;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown activation '", name, "' (expected relu, elu or tanh)"));
}

absl::StatusOr<int64_t> ValidateLayerSizes(absl::Span<const int64_t> layer_sizes) {
  if (layer_sizes.size() < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "an MLP needs at least 2 layer sizes (input and output), got ", layer_sizes.size()));
  }
  if (layer_sizes.size() > static_cast<size_t>(kMaxMlpLayers)) {
    return absl::InvalidArgumentError(absl::StrCat("an MLP may have at most ", kMaxMlpLayers,
                                                   " layer sizes, got ", layer_sizes.size()));
  }
  for (size_t i = 0; i < layer_sizes.size(); ++i) {
    if (layer_sizes[i] < 1 || layer_sizes[i] > kMaxMlpLayerSize) {
      return absl::InvalidArgumentError(absl::StrCat("layer size ", i, " (", layer_sizes[i],
                                                     ") must be in [1, ", kMaxMlpLayerSize, "]"));
    }
  }
  int64_t total = 0;
  for (size_t l = 0; l + 1 < layer_sizes.size(); ++l) {
    // Each term is at most 1e16 + 1e8 and we stop as soon as the sum passes 1e8: no overflow.
    total += layer_sizes[l + 1] * layer_sizes[l] + layer_sizes[l + 1];
    if (total > kMaxMlpParameters) {
      return absl::InvalidArgumentError(
          absl::StrCat("layer sizes [", absl::StrJoin(layer_sizes, ", "), "] need more than ",
                       kMaxMlpParameters, " parameters"));
    }
  }
  return total;
}

template <typename Scalar>
absl::StatusOr<MlpT<Scalar>> MlpT<Scalar>::Create(const std::vector<int64_t>& layer_sizes,
                                                  const MlpOptions& options) {
  absl::StatusOr<int64_t> n = ValidateLayerSizes(layer_sizes);
  if (!n.ok()) return n.status();
  if (ActivationName(options.activation) == "unknown") {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown activation code ", static_cast<uint32_t>(options.activation)));
  }
  MlpT net;
  net.layer_sizes_ = layer_sizes;
  net.activation_ = options.activation;
  net.num_parameters_ = *n;
  net.Allocate();
  net.Initialise(options);
  return net;
}

template <typename Scalar>
void MlpT<Scalar>::Allocate() {
  const int n = static_cast<int>(layer_sizes_.size()) - 1;
  weights_.assign(n, Matrix());
  biases_.assign(n, Vector());
  grad_weights_.assign(n, Matrix());
  grad_biases_.assign(n, Vector());
  for (int l = 0; l < n; ++l) {
    weights_[l] = Matrix::Zero(layer_sizes_[l + 1], layer_sizes_[l]);
    biases_[l] = Vector::Zero(layer_sizes_[l + 1]);
    grad_weights_[l] = Matrix::Zero(layer_sizes_[l + 1], layer_sizes_[l]);
    grad_biases_[l] = Vector::Zero(layer_sizes_[l + 1]);
  }
  inputs_.assign(n, Matrix());
  pre_.assign(n, Matrix());
}

template <typename Scalar>
void MlpT<Scalar>::Initialise(const MlpOptions& options) {
  std::mt19937_64 rng(options.seed);
  for (int l = 0; l < num_layers(); ++l) {
    const double fan_in = static_cast<double>(layer_sizes_[l]);
    const double fan_out = static_cast<double>(layer_sizes_[l + 1]);
    const double limit = options.init == WeightInit::kHeUniform
                             ? std::sqrt(6.0 / fan_in)
                             : std::sqrt(6.0 / (fan_in + fan_out));
    Scalar* w = weights_[l].data();  // column-major order
    for (Eigen::Index i = 0; i < weights_[l].size(); ++i) {
      w[i] = static_cast<Scalar>((2.0 * Uniform01(rng) - 1.0) * limit);
    }
    biases_[l].setZero();
  }
  if (options.zero_last_layer && num_layers() > 0) {
    weights_.back().setZero();
    biases_.back().setZero();
  }
}

template <typename Scalar>
std::string MlpT<Scalar>::ArchitectureString() const {
  return absl::StrCat("[", absl::StrJoin(layer_sizes_, ", "), "] ", ActivationName(activation_));
}

template <typename Scalar>
void MlpT<Scalar>::Activate(Matrix& z) const {
  switch (activation_) {
    case Activation::kRelu:
      z = z.cwiseMax(Scalar(0));
      break;
    case Activation::kElu:
      z = (z.array() > Scalar(0)).select(z.array(), z.array().min(Scalar(0)).expm1()).matrix();
      break;
    case Activation::kTanh:
      z = z.array().tanh().matrix();
      break;
  }
}

template <typename Scalar>
void MlpT<Scalar>::AddBiasAndActivate(const Vector& bias, Matrix& z) const {
  // One pass over z instead of two; the same operations in the same order, so the same result.
  switch (activation_) {
    case Activation::kRelu:
      z = (z.colwise() + bias).cwiseMax(Scalar(0));
      break;
    case Activation::kElu:
    case Activation::kTanh:
      z.colwise() += bias;
      Activate(z);
      break;
  }
}

namespace {

// z = act(w a + b) with the dense kernel (policy/dense_kernel.h) where it applies: float
// networks on an AVX-512 build, layers whose output size is a multiple of its tile. Returns
// false, leaving z untouched, otherwise.
template <typename Matrix, typename Input, typename Vector>
bool KernelLayer(const Matrix& w, const Input& a, const Vector& b, bool relu, Matrix& z) {
  if constexpr (std::is_same_v<typename Matrix::Scalar, float>) {
    if (!DenseKernelAvailable() || w.rows() % kDenseKernelRows != 0) return false;
    z.resize(w.rows(), a.cols());
    return DenseForward(w.data(), w.rows(), w.cols(), a.data(), a.outerStride(), a.cols(),
                        b.data(), relu, z.data(), z.rows());
  } else {
    return false;
  }
}

}  // namespace

template <typename Scalar>
typename MlpT<Scalar>::Matrix MlpT<Scalar>::Predict(const Eigen::Ref<const Matrix>& input) const {
  Matrix output, scratch;
  PredictInto(input, &output, &scratch);
  return output;
}

template <typename Scalar>
void MlpT<Scalar>::PredictInto(const Eigen::Ref<const Matrix>& input, Matrix* output,
                               Matrix* scratch) const {
  if (num_layers() == 0) Die("Predict on an empty network");
  if (input.rows() != input_size()) {
    Die(absl::StrCat("Predict: input has ", input.rows(), " rows, network ", ArchitectureString(),
                     " expects ", input_size()));
  }
  if (output == scratch) Die("PredictInto: output and scratch are the same matrix");
  // Layers alternate between the two buffers so that the last one writes *output; the first
  // layer reads `input` in place.
  const int n = num_layers();
  const Matrix* a = nullptr;
  for (int l = 0; l < n; ++l) {
    Matrix& z = (n - 1 - l) % 2 == 0 ? *output : *scratch;
    const bool hidden = l + 1 < n;
    const bool relu = hidden && activation_ == Activation::kRelu;
    if (l == 0 ? KernelLayer(weights_[l], input, biases_[l], relu, z)
               : KernelLayer(weights_[l], *a, biases_[l], relu, z)) {
      if (hidden && !relu) Activate(z);
      a = &z;
      continue;
    }
    if (l == 0) {
      z.noalias() = weights_[l] * input;
    } else {
      z.noalias() = weights_[l] * *a;
    }
    if (l + 1 < n) {
      AddBiasAndActivate(biases_[l], z);
    } else {
      z.colwise() += biases_[l];
    }
    a = &z;
  }
}

template <typename Scalar>
const typename MlpT<Scalar>::Matrix& MlpT<Scalar>::Forward(const Eigen::Ref<const Matrix>& input) {
  if (num_layers() == 0) Die("Forward on an empty network");
  if (input.rows() != input_size()) {
    Die(absl::StrCat("Forward: input has ", input.rows(), " rows, network ", ArchitectureString(),
                     " expects ", input_size()));
  }
  inputs_[0] = input;
  for (int l = 0; l < num_layers(); ++l) {
    if (!KernelLayer(weights_[l], inputs_[l], biases_[l], /*relu=*/false, pre_[l])) {
      pre_[l].noalias() = weights_[l] * inputs_[l];
      pre_[l].colwise() += biases_[l];
    }
    if (l + 1 < num_layers()) {
      if (activation_ == Activation::kRelu) {
        inputs_[l + 1] = pre_[l].cwiseMax(Scalar(0));  // one pass: copy and activate
      } else {
        inputs_[l + 1] = pre_[l];
        Activate(inputs_[l + 1]);
      }
    }
  }
  return pre_.back();
}

template <typename Scalar>
typename MlpT<Scalar>::Matrix MlpT<Scalar>::Backward(const Eigen::Ref<const Matrix>& grad_output) {
  if (num_layers() == 0) Die("Backward on an empty network");
  const Matrix& out = pre_.back();
  if (out.size() == 0) Die("Backward without a Forward");
  if (grad_output.rows() != out.rows() || grad_output.cols() != out.cols()) {
    Die(absl::StrCat("Backward: grad_output is ", grad_output.rows(), "x", grad_output.cols(),
                     ", the last Forward output is ", out.rows(), "x", out.cols()));
  }
  // Layer l writes dloss/dz_{l-1} into the hidden buffer l % 2, which layer l - 1 reads;
  // layer 0 writes dloss/dinput.
  Matrix* hidden[2] = {&grad_z_, &grad_in_};
  const int n = num_layers();
  for (int l = n - 1; l >= 0; --l) {
    Matrix* g_in = l == 0 ? &grad_input_ : hidden[l % 2];
    if (l == n - 1) {
      BackwardLayer(l, grad_output, g_in);
    } else {
      BackwardLayer(l, *hidden[(l + 1) % 2], g_in);
    }
  }
  return grad_input_;
}

template <typename Scalar>
void MlpT<Scalar>::BackwardLayer(int l, const Eigen::Ref<const Matrix>& g, Matrix* g_in) {
  grad_weights_[l].noalias() += g * inputs_[l].transpose();
  grad_biases_[l].noalias() += g.rowwise().sum();
  if (l == 0) {
    g_in->noalias() = weights_[l].transpose() * g;  // dloss/dinput
    return;
  }
  // dloss/da_l = W_l^T g: on the dense kernel over a transposed copy of W_l where it applies.
  bool done = false;
  if constexpr (std::is_same_v<Scalar, float>) {
    if (DenseKernelAvailable() && weights_[l].cols() % kDenseKernelRows == 0) {
      transposed_ = weights_[l].transpose();
      zeros_.setZero(weights_[l].cols());
      g_in->resize(weights_[l].cols(), g.cols());
      done = DenseForward(transposed_.data(), transposed_.rows(), transposed_.cols(), g.data(),
                          g.outerStride(), g.cols(), zeros_.data(), /*relu=*/false,
                          g_in->data(), g_in->rows());
    }
  }
  if (!done) g_in->noalias() = weights_[l].transpose() * g;
  // a_l = act(z_{l-1}): multiply by act'(z_{l-1}) elementwise.
  const auto z = pre_[l - 1].array();
  const auto a = inputs_[l].array();
  switch (activation_) {
    case Activation::kRelu:
      *g_in = (z > Scalar(0)).select(g_in->array(), Scalar(0)).matrix();
      break;
    case Activation::kElu:
      // For z <= 0, d/dz (exp(z) - 1) = exp(z) = a + 1.
      g_in->array() *= (z > Scalar(0)).select(Scalar(1), a + Scalar(1));
      break;
    case Activation::kTanh:
      g_in->array() *= Scalar(1) - a.square();
      break;
  }
}

template <typename Scalar>
void MlpT<Scalar>::ZeroGradients() {
  for (auto& g : grad_weights_) g.setZero();
  for (auto& g : grad_biases_) g.setZero();
}

template <typename Scalar>
void MlpT<Scalar>::GetParameters(std::vector<Scalar>* out) const {
  out->resize(num_parameters_);
  Scalar* p = out->data();
  for (int l = 0; l < num_layers(); ++l) {
    p = std::copy_n(weights_[l].data(), weights_[l].size(), p);
    p = std::copy_n(biases_[l].data(), biases_[l].size(), p);
  }
}

template <typename Scalar>
std::vector<Scalar> MlpT<Scalar>::Parameters() const {
  std::vector<Scalar> out;
  GetParameters(&out);
  return out;
}

template <typename Scalar>
void MlpT<Scalar>::GetGradients(std::vector<Scalar>* out) const {
  out->resize(num_parameters_);
  Scalar* p = out->data();
  for (int l = 0; l < num_layers(); ++l) {
    p = std::copy_n(grad_weights_[l].data(), grad_weights_[l].size(), p);
    p = std::copy_n(grad_biases_[l].data(), grad_biases_[l].size(), p);
  }
}

template <typename Scalar>
std::vector<Scalar> MlpT<Scalar>::Gradients() const {
  std::vector<Scalar> out;
  GetGradients(&out);
  return out;
}

template <typename Scalar>
absl::Status MlpT<Scalar>::SetParameters(absl::Span<const Scalar> values) {
  if (static_cast<int64_t>(values.size()) != num_parameters_) {
    return absl::InvalidArgumentError(absl::StrCat("SetParameters: got ", values.size(),
                                                   " values, network ", ArchitectureString(),
                                                   " has ", num_parameters_, " parameters"));
  }
  const Scalar* p = values.data();
  for (int l = 0; l < num_layers(); ++l) {
    std::copy_n(p, weights_[l].size(), weights_[l].data());
    p += weights_[l].size();
    std::copy_n(p, biases_[l].size(), biases_[l].data());
    p += biases_[l].size();
  }
  return absl::OkStatus();
}

template <typename Scalar>
absl::Status MlpT<Scalar>::CopyFrom(const MlpT& other) {
  if (!SameArchitecture(other)) {
    return absl::InvalidArgumentError(absl::StrCat("CopyFrom: architecture ",
                                                   other.ArchitectureString(), " differs from ",
                                                   ArchitectureString()));
  }
  weights_ = other.weights_;
  biases_ = other.biases_;
  return absl::OkStatus();
}

template <typename Scalar>
absl::Status MlpT<Scalar>::SoftUpdate(const MlpT& other, double tau) {
  if (!SameArchitecture(other)) {
    return absl::InvalidArgumentError(absl::StrCat("SoftUpdate: architecture ",
                                                   other.ArchitectureString(), " differs from ",
                                                   ArchitectureString()));
  }
  if (!(tau >= 0.0 && tau <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("SoftUpdate: tau (", tau, ") must be in [0, 1]"));
  }
  const Scalar t = static_cast<Scalar>(tau);
  const Scalar keep = static_cast<Scalar>(1.0 - tau);
  for (int l = 0; l < num_layers(); ++l) {
    weights_[l] = keep * weights_[l] + t * other.weights_[l];
    biases_[l] = keep * biases_[l] + t * other.biases_[l];
  }
  return absl::OkStatus();
}

template class MlpT<float>;
template class MlpT<double>;

}  // namespace rpl::policy
