#include "learner/policy_store.h"

#include <fcntl.h>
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

}  // namespace

std::string PolicyVersionFileName(uint64_t version) {
  return absl::StrFormat("%s%08d%s", kFilePrefix, version, kFileSuffix);
}

absl::StatusOr<std::unique_ptr<PolicyStore>> PolicyStore::Open(const PolicyStoreOptions& options) {
  std::unique_ptr<PolicyStore> store(new PolicyStore(options));
  if (!options.directory.empty()) RETURN_IF_ERROR(store->LoadDirectory());
  return store;
}

PolicyStore::~PolicyStore() { Close(); }

std::string PolicyStore::PathOf(uint64_t version) const {
  return (fs::path(options_.directory) / PolicyVersionFileName(version)).string();
}

absl::Status PolicyStore::LoadDirectory() {
  std::error_code ec;
  fs::create_directories(options_.directory, ec);
  if (ec) {
    return absl::InvalidArgumentError(absl::StrCat("policy store directory ", options_.directory,
                                                   ": cannot create: ", ec.message()));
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
    pub->kind = p->kind;
    pub->layer_sizes = p->actor.layer_sizes();
    pub->residual_active = p->residual_active;
    pub->weights_sha256 = Sha256Hex(bytes);
    pub->weights = std::move(bytes);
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
    ASSIGN_OR_RETURN(pub->weights, policy::SerializeWeights(weights));
    pub->weights_sha256 = Sha256Hex(pub->weights);
    // Persisting under the lock keeps files and numbers in publication order.
    if (!options_.directory.empty()) {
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
