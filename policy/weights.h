// The policy weight file: a versioned, checksummed binary holding a set of named networks,
// a uint64 policy version and a small string -> string metadata map. The byte layout is in
// policy/README.md. The same bytes travel over the policy API, so loading from a string is
// as strict as loading from a file.
#ifndef RPL_POLICY_WEIGHTS_H_
#define RPL_POLICY_WEIGHTS_H_

#include <cstdint>
#include <map>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "policy/mlp.h"

namespace rpl::policy {

inline constexpr char kWeightsMagic[4] = {'R', 'P', 'L', 'W'};
inline constexpr uint32_t kWeightsFormatVersion = 1;
// Limits on what a weight file may hold; a file beyond them is rejected before any large
// allocation.
inline constexpr size_t kMaxWeightsNameBytes = 1024;      // network name, metadata key
inline constexpr size_t kMaxWeightsValueBytes = 1 << 20;  // one metadata value
inline constexpr uint32_t kMaxWeightsEntries = 1024;      // networks, and metadata pairs

struct WeightSet {
  // Monotone policy version, e.g. the learner step that produced the weights.
  uint64_t version = 0;
  // Free-form provenance (config hash, git revision, observation layout, ...).
  std::map<std::string, std::string> metadata;
  // The networks by name, e.g. "actor", "critic". Stored as float32.
  std::map<std::string, Mlp> networks;
};

// 64-bit FNV-1a (offset basis 14695981039346656037, prime 1099511628211).
uint64_t Fnv1a64(absl::string_view bytes);

// Encodes `weights`. InvalidArgument if a name, key or value is longer than the limits above,
// there are more than kMaxWeightsEntries networks or metadata pairs, a network is empty, or a
// parameter is not finite (a diverged network is not worth shipping to a truck).
absl::StatusOr<std::string> SerializeWeights(const WeightSet& weights);

// Decodes bytes written by SerializeWeights; never crashes on arbitrary input. Errors
// (all DataLoss unless noted) say what is wrong and where:
//   "not an rpl weights file (magic ...)"      first 4 bytes are not "RPLW"
//   "unsupported weights format version N"    (Unimplemented) format version != 1
//   "truncated at byte B ... (network 'x', parameters)"  the data ends early
//   "checksum mismatch: stored ..., computed ..."       the content was altered
//   "... layer sizes ... / activation code ... / trailing bytes"  malformed content
// `source` (a path, or e.g. "policy server") prefixes every message.
absl::StatusOr<WeightSet> ParseWeights(absl::string_view bytes,
                                       absl::string_view source = "weights");

// Writes SerializeWeights(weights) to `path` atomically: to a temporary file in the same
// directory, fsync'ed, then renamed over `path`. On any failure the temporary file is removed
// and `path` is unchanged (a crash can leave a "*.tmp.*" file beside it, never a partial
// `path`). Errors name the path.
absl::Status SaveWeights(const std::string& path, const WeightSet& weights);

// Reads and parses `path`. NotFound if it cannot be opened; otherwise as ParseWeights, with
// the path in the message.
absl::StatusOr<WeightSet> LoadWeights(const std::string& path);

// Copies the parameters of network `name` into `net`, which must already have the same layer
// sizes and activation. NotFound if there is no such network (naming the ones there are),
// InvalidArgument on an architecture mismatch (naming both). `net` is unchanged on error.
template <typename Scalar>
absl::Status AssignNetwork(const WeightSet& weights, absl::string_view name, MlpT<Scalar>* net);

}  // namespace rpl::policy

#endif  // RPL_POLICY_WEIGHTS_H_
