#include "policy/weights.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <type_traits>
#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/atomic_file.h"
#include "common/status_macros.h"

namespace rpl::policy {
namespace {

// Fixed part of the file before the metadata: magic, format version, policy version.
constexpr size_t kHeaderBytes = 4 + 4 + 8;
constexpr size_t kChecksumBytes = 8;

void PutU32(uint32_t x, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((x >> (8 * i)) & 0xff));
}
void PutU64(uint64_t x, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((x >> (8 * i)) & 0xff));
}
void PutString(absl::string_view s, std::string* out) {
  PutU32(static_cast<uint32_t>(s.size()), out);
  out->append(s.data(), s.size());
}

uint32_t GetU32(const char* p) {
  uint32_t x = 0;
  for (int i = 0; i < 4; ++i)
    x |= static_cast<uint32_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return x;
}
uint64_t GetU64(const char* p) {
  uint64_t x = 0;
  for (int i = 0; i < 8; ++i)
    x |= static_cast<uint64_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return x;
}

// Bounds-checked little-endian reader. Every error names the source, the byte offset and what
// was being read (`what`, set by the caller as it walks the file).
class Reader {
 public:
  Reader(absl::string_view bytes, absl::string_view source) : bytes_(bytes), source_(source) {}

  size_t offset() const { return offset_; }
  size_t remaining() const { return bytes_.size() - offset_; }
  void set_what(std::string what) { what_ = std::move(what); }

  absl::Status Need(size_t n, absl::string_view field) const {
    if (n <= remaining()) return absl::OkStatus();
    return absl::DataLossError(absl::StrCat(
        source_, ": truncated at byte ", offset_, " of ", bytes_.size(), ": need ", n,
        " bytes for ", what_, field.empty() ? "" : " ", field, ", ", remaining(), " left"));
  }
  absl::StatusOr<uint32_t> U32(absl::string_view field) {
    absl::Status s = Need(4, field);
    if (!s.ok()) return s;
    uint32_t x = GetU32(bytes_.data() + offset_);
    offset_ += 4;
    return x;
  }
  absl::StatusOr<uint64_t> U64(absl::string_view field) {
    absl::Status s = Need(8, field);
    if (!s.ok()) return s;
    uint64_t x = GetU64(bytes_.data() + offset_);
    offset_ += 8;
    return x;
  }
  // A uint32 length, at most `max_len`, then that many bytes.
  absl::StatusOr<std::string> String(absl::string_view field, size_t max_len) {
    const size_t at = offset_;
    absl::StatusOr<uint32_t> len = U32(absl::StrCat(field, " length"));
    if (!len.ok()) return len.status();
    if (*len > max_len) {
      return Error(at, absl::StrCat(what_, " ", field, " length ", *len, " exceeds the limit of ",
                                    max_len, " bytes"));
    }
    absl::Status s = Need(*len, field);
    if (!s.ok()) return s;
    std::string out(bytes_.substr(offset_, *len));
    offset_ += *len;
    return out;
  }
  const char* Take(size_t n) {  // after a successful Need(n)
    const char* p = bytes_.data() + offset_;
    offset_ += n;
    return p;
  }

  absl::Status Error(size_t at, absl::string_view message) const {
    return absl::DataLossError(absl::StrCat(source_, ": ", message, " (at byte ", at, ")"));
  }

 private:
  absl::string_view bytes_;
  absl::string_view source_;
  size_t offset_ = 0;
  std::string what_ = "header";
};

absl::StatusOr<std::pair<std::string, Mlp>> ReadNetwork(Reader& r, uint32_t index) {
  r.set_what(absl::StrCat("network ", index));
  absl::StatusOr<std::string> name = r.String("name", kMaxWeightsNameBytes);
  if (!name.ok()) return name.status();
  const std::string label = absl::StrCat("network ", index, " '", absl::CHexEscape(*name), "'");
  r.set_what(label);

  const size_t activation_at = r.offset();
  absl::StatusOr<uint32_t> code = r.U32("activation");
  if (!code.ok()) return code.status();
  const auto activation = static_cast<Activation>(*code);
  if (ActivationName(activation) == "unknown") {
    return r.Error(activation_at, absl::StrCat(label, ": unknown activation code ", *code));
  }

  const size_t sizes_at = r.offset();
  absl::StatusOr<uint32_t> num_sizes = r.U32("layer count");
  if (!num_sizes.ok()) return num_sizes.status();
  if (*num_sizes < 2 || *num_sizes > static_cast<uint32_t>(kMaxMlpLayers)) {
    return r.Error(sizes_at, absl::StrCat(label, ": layer count ", *num_sizes, " must be in [2, ",
                                          kMaxMlpLayers, "]"));
  }
  std::vector<int64_t> sizes(*num_sizes);
  for (uint32_t i = 0; i < *num_sizes; ++i) {
    absl::StatusOr<uint32_t> s = r.U32("layer sizes");
    if (!s.ok()) return s.status();
    sizes[i] = *s;
  }
  absl::StatusOr<int64_t> expected = ValidateLayerSizes(sizes);
  if (!expected.ok()) {
    return r.Error(sizes_at, absl::StrCat(label, ": ", expected.status().message()));
  }

  const size_t count_at = r.offset();
  absl::StatusOr<uint64_t> count = r.U64("parameter count");
  if (!count.ok()) return count.status();
  if (*count != static_cast<uint64_t>(*expected)) {
    return r.Error(count_at,
                   absl::StrCat(label, ": parameter count ", *count, " does not match ", *expected,
                                " for layer sizes [", absl::StrJoin(sizes, ", "), "]"));
  }
  // Bounds check before any allocation of the size the file claims.
  absl::Status s = r.Need(static_cast<size_t>(*count) * 4, "parameters");
  if (!s.ok()) return s;

  MlpOptions options;
  options.activation = activation;
  options.zero_last_layer = true;
  absl::StatusOr<Mlp> net = Mlp::Create(sizes, options);
  if (!net.ok()) return r.Error(sizes_at, absl::StrCat(label, ": ", net.status().message()));
  const size_t params_at = r.offset();
  const char* p = r.Take(static_cast<size_t>(*count) * 4);
  std::vector<float> values(*count);
  for (size_t i = 0; i < values.size(); ++i) {
    values[i] = std::bit_cast<float>(GetU32(p + 4 * i));
    if (!std::isfinite(values[i])) {
      return r.Error(params_at + 4 * i,
                     absl::StrCat(label, ": parameter ", i, " is not finite (", values[i], ")"));
    }
  }
  s = net->SetParameters(values);
  if (!s.ok()) return s;
  return std::make_pair(*std::move(name), *std::move(net));
}

}  // namespace

uint64_t Fnv1a64(absl::string_view bytes) {
  uint64_t h = 14695981039346656037ull;
  for (char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

absl::StatusOr<std::string> SerializeWeights(const WeightSet& weights) {
  if (weights.metadata.size() > kMaxWeightsEntries ||
      weights.networks.size() > kMaxWeightsEntries) {
    return absl::InvalidArgumentError(absl::StrCat(
        "a weight set may hold at most ", kMaxWeightsEntries, " networks and metadata pairs, got ",
        weights.networks.size(), " and ", weights.metadata.size()));
  }
  std::string out;
  out.append(kWeightsMagic, 4);
  PutU32(kWeightsFormatVersion, &out);
  PutU64(weights.version, &out);
  PutU32(static_cast<uint32_t>(weights.metadata.size()), &out);
  for (const auto& [key, value] : weights.metadata) {
    if (key.size() > kMaxWeightsNameBytes || value.size() > kMaxWeightsValueBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat("metadata '", absl::CHexEscape(key.substr(0, 64)), "': key (", key.size(),
                       " bytes) or value (", value.size(), " bytes) exceeds the limit of ",
                       kMaxWeightsNameBytes, " / ", kMaxWeightsValueBytes, " bytes"));
    }
    PutString(key, &out);
    PutString(value, &out);
  }
  PutU32(static_cast<uint32_t>(weights.networks.size()), &out);
  std::vector<float> values;
  for (const auto& [name, net] : weights.networks) {
    if (name.size() > kMaxWeightsNameBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat("network name '", absl::CHexEscape(name.substr(0, 64)),
                       "...' is longer than ", kMaxWeightsNameBytes, " bytes"));
    }
    if (net.num_layers() == 0) {
      return absl::InvalidArgumentError(absl::StrCat("network '", name, "' is empty"));
    }
    PutString(name, &out);
    PutU32(static_cast<uint32_t>(net.activation()), &out);
    PutU32(static_cast<uint32_t>(net.layer_sizes().size()), &out);
    for (int64_t s : net.layer_sizes()) PutU32(static_cast<uint32_t>(s), &out);
    PutU64(static_cast<uint64_t>(net.num_parameters()), &out);
    net.GetParameters(&values);
    out.reserve(out.size() + 4 * values.size() + kChecksumBytes);
    for (size_t i = 0; i < values.size(); ++i) {
      if (!std::isfinite(values[i])) {
        return absl::InvalidArgumentError(absl::StrCat("network '", name, "': parameter ", i,
                                                       " is not finite (", values[i], ")"));
      }
      PutU32(std::bit_cast<uint32_t>(values[i]), &out);
    }
  }
  PutU64(Fnv1a64(out), &out);
  return out;
}

absl::StatusOr<WeightSet> ParseWeights(absl::string_view bytes, absl::string_view source) {
  if (bytes.empty()) {
    return absl::DataLossError(absl::StrCat(source, ": truncated at byte 0: no data"));
  }
  const size_t magic_bytes = std::min<size_t>(4, bytes.size());
  if (bytes.substr(0, magic_bytes) != absl::string_view(kWeightsMagic, magic_bytes)) {
    return absl::DataLossError(absl::StrCat(source, ": not an rpl weights file (magic \"",
                                            absl::CHexEscape(bytes.substr(0, 4)),
                                            "\", expected \"RPLW\")"));
  }
  Reader r(bytes, source);
  absl::Status s = r.Need(4, "magic");
  if (!s.ok()) return s;
  r.Take(4);
  absl::StatusOr<uint32_t> format = r.U32("format version");
  if (!format.ok()) return format.status();
  if (*format != kWeightsFormatVersion) {
    return absl::UnimplementedError(absl::StrCat(source, ": unsupported weights format version ",
                                                 *format, " (this build reads version ",
                                                 kWeightsFormatVersion, ")"));
  }
  WeightSet out;
  absl::StatusOr<uint64_t> version = r.U64("policy version");
  if (!version.ok()) return version.status();
  out.version = *version;

  const size_t meta_at = r.offset();
  absl::StatusOr<uint32_t> num_meta = r.U32("metadata count");
  if (!num_meta.ok()) return num_meta.status();
  if (*num_meta > kMaxWeightsEntries) {
    return r.Error(meta_at, absl::StrCat("metadata count ", *num_meta, " exceeds the limit of ",
                                         kMaxWeightsEntries));
  }
  for (uint32_t i = 0; i < *num_meta; ++i) {
    r.set_what(absl::StrCat("metadata entry ", i));
    const size_t at = r.offset();
    absl::StatusOr<std::string> key = r.String("key", kMaxWeightsNameBytes);
    if (!key.ok()) return key.status();
    absl::StatusOr<std::string> value = r.String("value", kMaxWeightsValueBytes);
    if (!value.ok()) return value.status();
    if (!out.metadata.emplace(*std::move(key), *std::move(value)).second) {
      return r.Error(at, absl::StrCat("metadata entry ", i, ": duplicate key"));
    }
  }

  r.set_what("network count");
  const size_t nets_at = r.offset();
  absl::StatusOr<uint32_t> num_nets = r.U32("");
  if (!num_nets.ok()) return num_nets.status();
  if (*num_nets > kMaxWeightsEntries) {
    return r.Error(nets_at, absl::StrCat("network count ", *num_nets, " exceeds the limit of ",
                                         kMaxWeightsEntries));
  }
  for (uint32_t i = 0; i < *num_nets; ++i) {
    const size_t at = r.offset();
    absl::StatusOr<std::pair<std::string, Mlp>> net = ReadNetwork(r, i);
    if (!net.ok()) return net.status();
    const std::string name = net->first;
    if (!out.networks.emplace(std::move(net->first), std::move(net->second)).second) {
      return r.Error(
          at, absl::StrCat("network ", i, ": duplicate name '", absl::CHexEscape(name), "'"));
    }
  }

  r.set_what("checksum");
  const size_t checksum_at = r.offset();
  absl::StatusOr<uint64_t> stored = r.U64("");
  if (!stored.ok()) return stored.status();
  if (r.remaining() != 0) {
    return r.Error(r.offset(), absl::StrCat(r.remaining(),
                                            " unexpected trailing bytes after the "
                                            "checksum"));
  }
  const uint64_t computed = Fnv1a64(bytes.substr(0, checksum_at));
  if (*stored != computed) {
    return absl::DataLossError(absl::StrFormat(
        "%s: checksum mismatch: stored %016x, computed %016x over %d bytes (file corrupt)", source,
        *stored, computed, checksum_at));
  }
  return out;
}

absl::Status SaveWeights(const std::string& path, const WeightSet& weights) {
  absl::StatusOr<std::string> bytes = SerializeWeights(weights);
  if (!bytes.ok()) {
    return absl::Status(bytes.status().code(), absl::StrCat(path, ": ", bytes.status().message()));
  }
  return WriteFileAtomically(path, *bytes);
}

absl::StatusOr<WeightSet> LoadWeights(const std::string& path) {
  ASSIGN_OR_RETURN(const std::string bytes, ReadFileToString(path, "weights file"));
  return ParseWeights(bytes, path);
}

template <typename Scalar>
absl::Status AssignNetwork(const WeightSet& weights, absl::string_view name, MlpT<Scalar>* net) {
  auto it = weights.networks.find(std::string(name));
  if (it == weights.networks.end()) {
    std::vector<std::string> names;
    for (const auto& [n, unused] : weights.networks) names.push_back(n);
    return absl::NotFoundError(absl::StrCat(
        "no network '", name, "' in the weights (they hold: ", absl::StrJoin(names, ", "), ")"));
  }
  const Mlp& src = it->second;
  if (src.layer_sizes() != net->layer_sizes() || src.activation() != net->activation()) {
    return absl::InvalidArgumentError(
        absl::StrCat("network '", name, "' in the weights is ", src.ArchitectureString(),
                     ", the network to load into is ", net->ArchitectureString()));
  }
  const std::vector<float> values = src.Parameters();
  if constexpr (std::is_same_v<Scalar, float>) {
    return net->SetParameters(values);
  } else {
    return net->SetParameters(std::vector<Scalar>(values.begin(), values.end()));
  }
}

template absl::Status AssignNetwork<float>(const WeightSet&, absl::string_view, MlpT<float>*);
template absl::Status AssignNetwork<double>(const WeightSet&, absl::string_view, MlpT<double>*);

}  // namespace rpl::policy
