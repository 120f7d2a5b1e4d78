// The learner's store of published policy versions: what the policy service serves.
//
// Publish() numbers versions 1, 2, 3, ... (never reusing a number), stamps the number and the
// publication time into the weight bytes, computes their SHA-256 and keeps every version in
// memory. With a directory, each version is also written there as policy_vNNNNNNNN.rplw
// (atomically: a temporary file, fsync, rename) and the store reloads them on Open(); the
// numbering continues after the highest number found on disk, so a restarted learner never
// hands out a number twice. Streaming readers wait for new versions with WaitForNewer().
//
// Signing (docs/security.md): with a signing key every version is signed when published (an
// Ed25519 signature over its canonical manifest, common/policy_manifest.h) and the signature
// is stored beside the weights as policy_vNNNNNNNN.sig (written before the .rplw, so no
// version is ever on disk without it); Open() then loads only versions whose stored signature
// verifies under that key. A directory store is locked (flock on DIR/.lock) while open, so a
// second process (e.g. `rpl policy rollback` beside a running learner) cannot hand out the
// same numbers.
//
// Thread-safe: every method may be called concurrently from any number of threads without
// external synchronization.
#ifndef RPL_LEARNER_POLICY_STORE_H_
#define RPL_LEARNER_POLICY_STORE_H_

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/policy_manifest.h"
#include "common/signing.h"
#include "learner/agent_eval.h"
#include "policy/controller.h"

namespace rpl::learner {

// One published version. Immutable once published; shared by readers.
struct PublishedPolicy {
  uint64_t version = 0;             // 1, 2, 3, ...
  int64_t create_time_unix_ms = 0;  // publication time, ms since the Unix epoch
  policy::AgentKind kind = policy::AgentKind::kRpl;
  std::vector<int64_t> layer_sizes;  // of the actor network, input first
  bool residual_active = true;
  std::string weights;         // the RPLW bytes (a policy file)
  std::string weights_sha256;  // SHA-256 of `weights`, lowercase hex
  // A rollback re-publishes the weights of version rollback_to_version under this number.
  bool rollback = false;
  uint64_t rollback_to_version = 0;
  // The Ed25519 signature of manifest() and the signing key's id; both empty when unsigned.
  std::string signature;
  std::string signing_key_id;

  // What is signed (key_id = signing_key_id).
  PolicyManifest manifest() const;
};

struct PolicyStoreOptions {
  // Where versions are persisted and reloaded from; created when missing. Empty (the
  // default): memory only.
  std::string directory;
  // Signs every published version, and verifies every stored one on Open(). Null (the
  // default): versions are published unsigned and stored signatures are kept unverified.
  std::shared_ptr<const SigningKey> signing_key;
};

class PolicyStore {
 public:
  // The metadata key that carries the publication time inside the weight bytes.
  static constexpr char kCreateTimeKey[] = "create_time_unix_ms";
  // The metadata key that marks a rollback and names the version whose weights it carries.
  static constexpr char kRollbackToKey[] = "rollback_to_version";

  // Opens a store. With a directory, loads every policy_v*.rplw there. A file that cannot be
  // read or parsed, or whose content does not match its name, is skipped: its error (naming
  // the file) is kept in load_errors() and printed to stderr. With a signing key, a version
  // whose .sig file is missing, damaged, of another key or does not verify is skipped the same
  // way (its number is still never reused). Errors: InvalidArgument or Internal naming the
  // directory when it cannot be created or listed, FailedPrecondition when another process
  // holds the directory's lock.
  static absl::StatusOr<std::unique_ptr<PolicyStore>> Open(const PolicyStoreOptions& options);

  ~PolicyStore();
  PolicyStore(const PolicyStore&) = delete;
  PolicyStore& operator=(const PolicyStore&) = delete;

  // Publishes `policy` as the next version and returns it. Errors: InvalidArgument when the
  // policy cannot be encoded (e.g. a non-finite parameter), Internal naming the file when
  // persisting fails (then nothing is published). FailedPrecondition after Close().
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> Publish(const AgentPolicy& policy);
  // The same for a policy file's bytes (as LoadAgentPolicy reads them); `source` names them
  // in errors. InvalidArgument/DataLoss when the bytes are not a valid policy file. The stored
  // bytes are re-encoded with the new version number and the publication time.
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PublishBytes(
      absl::string_view weights, absl::string_view source = "policy");

  // Publishes a rollback: the weights of version `to_version` (for a rollback of a rollback,
  // of the version that one carried) as the next version number, marked rollback=true with
  // rollback_to_version, stamped and signed like any publication. NotFound when `to_version`
  // is not held; otherwise as Publish.
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PublishRollback(uint64_t to_version);

  // The newest version; nullptr when nothing has been published.
  std::shared_ptr<const PublishedPolicy> Latest() const;
  // A given version; NotFound naming it when it was never published (or its file was skipped).
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> Get(uint64_t version) const;
  // Every version held, oldest first.
  std::vector<std::shared_ptr<const PublishedPolicy>> List() const;
  // The newest version number; 0 when nothing has been published.
  uint64_t latest_version() const;

  // Blocks until a version newer than `after` exists, `deadline` passes or the store is
  // closed (or Interrupt() is called), and returns the versions newer than `after`, oldest
  // first (empty on timeout, interruption or close).
  std::vector<std::shared_ptr<const PublishedPolicy>> WaitForNewer(uint64_t after,
                                                                   absl::Time deadline) const;
  // Wakes every WaitForNewer() call now (they return what is there, possibly nothing).
  void Interrupt();
  // Wakes every waiter for good: later WaitForNewer() calls return at once and Publish fails.
  void Close();
  bool closed() const;

  // Errors met while loading the directory, one per skipped file.
  const std::vector<std::string>& load_errors() const { return load_errors_; }

 private:
  explicit PolicyStore(PolicyStoreOptions options) : options_(std::move(options)) {}
  absl::Status LoadDirectory();
  absl::StatusOr<std::shared_ptr<const PublishedPolicy>> PublishWeightSet(
      policy::WeightSet weights, const AgentPolicy& policy);
  std::string PathOf(uint64_t version) const;
  std::string SignaturePathOf(uint64_t version) const;

  const PolicyStoreOptions options_;
  std::vector<std::string> load_errors_;  // written by Open() only
  int lock_fd_ = -1;                      // the directory's flock, held until destruction

  mutable std::mutex mutex_;
  mutable std::condition_variable published_;  // notified by Publish, Interrupt, Close
  std::vector<std::shared_ptr<const PublishedPolicy>> versions_ ABSL_GUARDED_BY(mutex_);
  uint64_t next_version_ ABSL_GUARDED_BY(mutex_) = 1;
  uint64_t interrupts_ ABSL_GUARDED_BY(mutex_) = 0;
  bool closed_ ABSL_GUARDED_BY(mutex_) = false;
};

// The file name of a version inside a store directory: "policy_v00000042.rplw".
std::string PolicyVersionFileName(uint64_t version);
// The file name of its signature: "policy_v00000042.sig".
std::string PolicySignatureFileName(uint64_t version);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_POLICY_STORE_H_
