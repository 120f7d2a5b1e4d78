#include "learner/policy_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/atomic_file.h"
#include "common/sha256.h"
#include "common/status_macros.h"
#include "policy/weights.h"

namespace rpl::learner {
namespace {

namespace fs = std::filesystem;

constexpr char kFilePrefix[] = "policy_v";
constexpr char kFileSuffix[] = ".rplw";
constexpr char kSignatureSuffix[] = ".sig";
constexpr char kLockFile[] = ".lock";

int64_t NowUnixMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// The version number in a store file name, or 0 when `name` is not one.
uint64_t VersionOfFileName(const std::string& name) {
  if (!absl::StartsWith(name, kFilePrefix) || !absl::EndsWith(name, kFileSuffix)) return 0;
  const std::string digits = name.substr(
      sizeof(kFilePrefix) - 1, name.size() - (sizeof(kFilePrefix) - 1) - (sizeof(kFileSuffix) - 1));
  if (digits.empty() || !std::all_of(digits.begin(), digits.end(), ::isdigit)) return 0;
  uint64_t v = 0;
  if (!absl::SimpleAtoi(digits, &v)) return 0;
  return v;
}

// The .sig file: "key_id HEX\nsignature HEX\n".
std::string FormatSignatureFile(const PublishedPolicy& p) {
  return absl::StrCat("key_id ", p.signing_key_id, "\nsignature ", HexEncode(p.signature), "\n");
}

absl::Status ParseSignatureFile(const std::string& text, std::string* key_id,
                                std::string* signature) {
  std::istringstream in(text);
  std::string k1, v1, k2, v2, extra;
  if (!(in >> k1 >> v1 >> k2 >> v2) || k1 != "key_id" || k2 != "signature" || (in >> extra)) {
    return absl::DataLossError("not a signature file (want 'key_id HEX' and 'signature HEX')");
  }
  auto sig = HexDecode(v2);
  if (!sig.ok() || sig->size() != kSignatureBytes) {
    return absl::DataLossError(
        absl::StrCat("the signature is not ", 2 * kSignatureBytes, " hex digits"));
  }
  *key_id = v1;
  *signature = *std::move(sig);
  return absl::OkStatus();
}

}  // namespace

std::string PolicyVersionFileName(uint64_t version) {
  return absl::StrFormat("%s%08d%s", kFilePrefix, version, kFileSuffix);
}

std::string PolicySignatureFileName(uint64_t version) {
  return absl::StrFormat("%s%08d%s", kFilePrefix, version, kSignatureSuffix);
}

PolicyManifest PublishedPolicy::manifest() const {
  PolicyManifest m;
  m.version = version;
  m.create_time_unix_ms = create_time_unix_ms;
  m.agent_kind = policy::AgentKindName(kind);
  m.layer_sizes = layer_sizes;
  m.weights_sha256 = weights_sha256;
  m.weights_size_bytes = weights.size();
  m.residual_active = residual_active;
  m.rollback = rollback;
  m.rollback_to_version = rollback_to_version;
  m.key_id = signing_key_id;
  return m;
}

absl::StatusOr<std::unique_ptr<PolicyStore>> PolicyStore::Open(const PolicyStoreOptions& options) {
  std::unique_ptr<PolicyStore> store(new PolicyStore(options));
  if (!options.directory.empty()) RETURN_IF_ERROR(store->LoadDirectory());
  return store;
}

PolicyStore::~PolicyStore() {
  Close();
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

std::string PolicyStore::PathOf(uint64_t version) const {
  return (fs::path(options_.directory) / PolicyVersionFileName(version)).string();
}

std::string PolicyStore::SignaturePathOf(uint64_t version) const {
  return (fs::path(options_.directory) / PolicySignatureFileName(version)).string();
}

absl::Status PolicyStore::LoadDirectory() {
  std::error_code ec;
  fs::create_directories(options_.directory, ec);
  if (ec) {
    return absl::InvalidArgumentError(absl::StrCat("policy store directory ", options_.directory,
                                                   ": cannot create: ", ec.message()));
  }
  const std::string lock_path = (fs::path(options_.directory) / kLockFile).string();
  lock_fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) {
    return absl::InternalError(
        absl::StrCat("policy store ", lock_path, ": cannot open: ", std::strerror(errno)));
  }
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "policy store directory ", options_.directory,
        " is in use by another process (a running learner?): stop it first (", lock_path, ")"));
  }
  std::vector<std::pair<uint64_t, std::string>> files;
  for (fs::directory_iterator it(options_.directory, ec), end; !ec && it != end; it.increment(ec)) {
    const uint64_t v = VersionOfFileName(it->path().filename().string());
    if (v > 0) files.emplace_back(v, it->path().string());
  }
  if (ec) {
    return absl::InternalError(absl::StrCat("policy store directory ", options_.directory,
                                            ": cannot list: ", ec.message()));
  }
  std::sort(files.begin(), files.end());
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& file : files) {
    // Not a structured binding: clang before 16 cannot capture one in the lambda below.
    const uint64_t v = file.first;
    const std::string& path = file.second;
    // Numbers seen on disk are never handed out again, even when their file is unusable.
    next_version_ = std::max(next_version_, v + 1);
    auto skip = [&](absl::string_view why) {
      // Parse errors already start with the path.
      std::string msg = absl::StartsWith(why, path)
                            ? absl::StrCat("policy store: skipping ", why)
                            : absl::StrCat("policy store: skipping ", path, ": ", why);
      std::fprintf(stderr, "%s\n", msg.c_str());
      load_errors_.push_back(std::move(msg));
    };
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      skip("cannot open");
      continue;
    }
    std::ostringstream buf;
    buf << in.rdbuf();
    std::string bytes = std::move(buf).str();
    auto w = policy::ParseWeights(bytes, path);
    if (!w.ok()) {
      skip(w.status().message());
      continue;
    }
    auto p = PolicyFromWeights(*w);
    if (!p.ok()) {
      skip(p.status().message());
      continue;
    }
    if (w->version != v) {
      skip(absl::StrCat("holds version ", w->version, ", its name says ", v));
      continue;
    }
    auto pub = std::make_shared<PublishedPolicy>();
    pub->version = v;
    auto t = w->metadata.find(kCreateTimeKey);
    if (t != w->metadata.end()) (void)absl::SimpleAtoi(t->second, &pub->create_time_unix_ms);
    auto r = w->metadata.find(kRollbackToKey);
    if (r != w->metadata.end()) {
      if (!absl::SimpleAtoi(r->second, &pub->rollback_to_version) ||
          pub->rollback_to_version == 0 || pub->rollback_to_version >= v) {
        skip(absl::StrCat("bad ", kRollbackToKey, " '", r->second, "'"));
        continue;
      }
      pub->rollback = true;
    }
    pub->kind = p->kind;
    pub->layer_sizes = p->actor.layer_sizes();
    pub->residual_active = p->residual_active;
    pub->weights_sha256 = Sha256Hex(bytes);
    pub->weights = std::move(bytes);
    // The signature beside it.
    const std::string sig_path = SignaturePathOf(v);
    std::ifstream sig_in(sig_path);
    if (sig_in) {
      std::ostringstream sig_text;
      sig_text << sig_in.rdbuf();
      if (absl::Status s =
              ParseSignatureFile(sig_text.str(), &pub->signing_key_id, &pub->signature);
          !s.ok()) {
        skip(absl::StrCat(sig_path, ": ", s.message()));
        continue;
      }
    }
    if (const SigningKey* key = options_.signing_key.get()) {
      if (pub->signature.empty()) {
        skip(absl::StrCat("unsigned (no ", sig_path, "), and this store signs with key ",
                          key->key_id()));
        continue;
      }
      if (pub->signing_key_id != key->key_id()) {
        skip(absl::StrCat("signed by key ", pub->signing_key_id, ", this store's key is ",
                          key->key_id()));
        continue;
      }
      if (!key->public_key().Verify(CanonicalManifestBytes(pub->manifest()), pub->signature)) {
        skip(absl::StrCat("the signature in ", sig_path,
                          " does not verify (the version or its signature was altered)"));
        continue;
      }
    }
    versions_.push_back(std::move(pub));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PolicyStore::Publish(
    const AgentPolicy& policy) {
  return PublishWeightSet(PolicyToWeights(policy, 0), policy);
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PolicyStore::PublishBytes(
    absl::string_view weights, absl::string_view source) {
  ASSIGN_OR_RETURN(policy::WeightSet w, policy::ParseWeights(weights, source));
  auto p = PolicyFromWeights(w);
  if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat(source, ": ", p.status().message()));
  w.metadata.erase(kRollbackToKey);  // only PublishRollback makes rollbacks
  return PublishWeightSet(std::move(w), *p);
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PolicyStore::PublishRollback(
    uint64_t to_version) {
  ASSIGN_OR_RETURN(std::shared_ptr<const PublishedPolicy> target, Get(to_version));
  const uint64_t original = target->rollback ? target->rollback_to_version : to_version;
  ASSIGN_OR_RETURN(policy::WeightSet w,
                   policy::ParseWeights(target->weights, PolicyVersionFileName(to_version)));
  auto p = PolicyFromWeights(w);
  if (!p.ok()) return p.status();
  w.metadata[kRollbackToKey] = absl::StrCat(original);
  return PublishWeightSet(std::move(w), *p);
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PolicyStore::PublishWeightSet(
    policy::WeightSet weights, const AgentPolicy& policy) {
  auto pub = std::make_shared<PublishedPolicy>();
  pub->kind = policy.kind;
  pub->layer_sizes = policy.actor.layer_sizes();
  pub->residual_active = policy.residual_active;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return absl::FailedPreconditionError("policy store is closed");
    pub->version = next_version_;
    pub->create_time_unix_ms = NowUnixMs();
    weights.version = pub->version;
    weights.metadata[kCreateTimeKey] = absl::StrCat(pub->create_time_unix_ms);
    auto r = weights.metadata.find(kRollbackToKey);
    if (r != weights.metadata.end()) {
      pub->rollback = true;
      (void)absl::SimpleAtoi(r->second, &pub->rollback_to_version);
    }
    ASSIGN_OR_RETURN(pub->weights, policy::SerializeWeights(weights));
    pub->weights_sha256 = Sha256Hex(pub->weights);
    if (const SigningKey* key = options_.signing_key.get()) {
      pub->signing_key_id = key->key_id();
      ASSIGN_OR_RETURN(pub->signature, key->Sign(CanonicalManifestBytes(pub->manifest())));
    }
    // Persisting under the lock keeps files and numbers in publication order. The signature
    // goes first: a version file never exists without it.
    if (!options_.directory.empty()) {
      if (!pub->signature.empty()) {
        RETURN_IF_ERROR(
            WriteFileAtomically(SignaturePathOf(pub->version), FormatSignatureFile(*pub)));
      }
      RETURN_IF_ERROR(WriteFileAtomically(PathOf(pub->version), pub->weights));
    }
    ++next_version_;
    versions_.push_back(pub);
  }
  published_.notify_all();
  return pub;
}

std::shared_ptr<const PublishedPolicy> PolicyStore::Latest() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return versions_.empty() ? nullptr : versions_.back();
}

absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PolicyStore::Get(uint64_t version) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = std::lower_bound(
      versions_.begin(), versions_.end(), version,
      [](const std::shared_ptr<const PublishedPolicy>& p, uint64_t v) { return p->version < v; });
  if (it == versions_.end() || (*it)->version != version) {
    return absl::NotFoundError(
        absl::StrCat("policy version ", version, " is not published (",
                     versions_.empty() ? std::string("none are")
                                       : absl::StrCat("versions ", versions_.front()->version, "..",
                                                      versions_.back()->version, " are held"),
                     ")"));
  }
  return *it;
}

std::vector<std::shared_ptr<const PublishedPolicy>> PolicyStore::List() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return versions_;
}

uint64_t PolicyStore::latest_version() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return versions_.empty() ? 0 : versions_.back()->version;
}

std::vector<std::shared_ptr<const PublishedPolicy>> PolicyStore::WaitForNewer(
    uint64_t after, absl::Time deadline) const {
  std::unique_lock<std::mutex> lock(mutex_);
  const uint64_t interrupts = interrupts_;
  auto newer = [&] { return !versions_.empty() && versions_.back()->version > after; };
  // Bounded, so that an infinite deadline does not overflow the clock arithmetic.
  const auto until = absl::ToChronoTime(std::min(deadline, absl::Now() + absl::Hours(1)));
  published_.wait_until(lock, until,
                        [&] { return newer() || closed_ || interrupts_ != interrupts; });
  std::vector<std::shared_ptr<const PublishedPolicy>> out;
  for (const auto& p : versions_) {
    if (p->version > after) out.push_back(p);
  }
  return out;
}

void PolicyStore::Interrupt() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++interrupts_;
  }
  published_.notify_all();
}

void PolicyStore::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  published_.notify_all();
}

bool PolicyStore::closed() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return closed_;
}

}  // namespace rpl::learner
