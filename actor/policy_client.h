// The vehicle's side of the policy API: fetches (or watches for) published policy versions,
// verifies them and hands back a ready-to-use AgentPolicy.
//
// Every version is checked before it is returned: with trusted keys, its signature (over the
// canonical manifest, common/policy_manifest.h) verifies under one of them (an unsigned version
// passes only when signatures are not required); the SHA-256 of the weight bytes equals the
// advertised digest, the bytes parse as a policy file (policy::ParseWeights), the version,
// agent kind, residual flag and actor layer sizes inside them equal the advertised metadata,
// and every parameter is finite. Anything else is rejected with a status naming the reason
// (DataLoss for damaged bytes, FailedPrecondition for metadata that does not match,
// PermissionDenied for a signature problem); a rejected version is never returned in part. The
// status also carries a short reason label (RejectReasonOf), as the actor's
// rpl_actor_policy_rejects_total{reason} counts it.
//
// Thread-safe: a PolicyClient may be used from several threads at once, with at most one
// Watch() in progress (Cancel() ends that one).
#ifndef RPL_ACTOR_POLICY_CLIENT_H_
#define RPL_ACTOR_POLICY_CLIENT_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/signing.h"
#include "common/tls.h"
#include "grpcpp/grpcpp.h"
#include "policy/agent_policy.h"
#include "rpl/v1/policy.grpc.pb.h"

namespace rpl::actor {

// Reason labels of rejected versions.
inline constexpr char kRejectUnsigned[] = "unsigned";           // no signature, one required
inline constexpr char kRejectUnknownKey[] = "unknown_key";      // signed by an untrusted key
inline constexpr char kRejectBadSignature[] = "bad_signature";  // does not verify
inline constexpr char kRejectSha256[] = "sha256";               // digest or size mismatch
inline constexpr char kRejectShape[] = "shape";                 // layer sizes mismatch
inline constexpr char kRejectNonFinite[] = "non_finite";        // NaN or infinite parameter
inline constexpr char kRejectMetadata[] = "metadata";           // other metadata mismatch
inline constexpr char kRejectMalformed[] = "malformed";         // unparsable, version 0, empty
inline constexpr char kRejectAgentKind[] = "agent_kind";        // the actor's other agent
inline constexpr char kRejectObservation[] =
    "observation";  // reads another state (sim.observation)
inline constexpr char kRejectGearbox[] = "gearbox";             // trained for other gears
inline constexpr char kRejectOlderVersion[] = "older_version";  // not newer than the applied
inline constexpr char kRejectVersionConflict[] = "version_conflict";  // same number, other bytes
inline constexpr char kRejectExpired[] = "expired";                   // older than max_policy_age_s
inline constexpr char kRejectStoredState[] = "stored_state";  // the actor's state file is damaged

// The reason label a verification error carries; kRejectMalformed when it carries none.
std::string RejectReasonOf(const absl::Status& status);
// `status` with the reason label attached.
absl::Status WithRejectReason(absl::Status status, absl::string_view reason);

// What the vehicle requires of signatures.
struct PolicyTrust {
  // The public keys whose signatures are accepted.
  TrustedKeys keys;
  // Reject unsigned versions. (With no keys every signature is ignored: nothing to check.)
  bool require_signed = false;
};

struct PolicyClientOptions {
  // The policy server, "host:port"; required.
  std::string server_address;
  // This vehicle's id, sent with every request; required.
  std::string vehicle_id;
  // Deadline of each unary call. Default 5 s.
  absl::Duration rpc_timeout = absl::Seconds(5);
  // Signature checks of every received version; null: none (digest, shape, finiteness only).
  std::shared_ptr<const PolicyTrust> trust;
  // Transport security (common/tls.h): with tls.enabled() the channel verifies the server
  // against tls.ca and presents tls.cert / tls.key; otherwise plaintext.
  TlsConfig tls = {};
  // Watch() waits for the server to be reachable (gRPC wait-for-ready) instead of failing at
  // once with UNAVAILABLE while it is down; Cancel() still ends the wait. The vehicles set it,
  // so that a watch is re-established as soon as a restarted learner listens again (the
  // channel retries its connection every 100 ms to 2 s, PolicyClient::Create).
  bool watch_wait_for_ready = false;

  // InvalidArgument naming the first bad field.
  absl::Status Validate() const;
};

// A verified policy version.
struct FetchedPolicy {
  uint64_t version = 0;
  int64_t create_time_unix_ms = 0;
  std::string weights;         // the policy file's bytes, verbatim
  std::string weights_sha256;  // lowercase hex
  policy::AgentPolicy policy;
  bool rollback = false;
  uint64_t rollback_to_version = 0;
  std::string signing_key_id;  // empty when unsigned
  bool signature_verified = false;
  // The message exactly as received (weights, manifest fields and signature included), e.g. to
  // keep it on disk and verify it again later (actor/policy_state.h). Never null in a
  // FetchedPolicy that VerifyPolicyVersion returned.
  std::shared_ptr<const rpl::v1::PolicyVersion> received;
};

// Verifies `message` as described above (signatures under `trust`, none when null) and returns
// the policy it carries.
absl::StatusOr<FetchedPolicy> VerifyPolicyVersion(const rpl::v1::PolicyVersion& message,
                                                  const PolicyTrust* trust = nullptr);

class PolicyClient {
 public:
  // A client over a channel to options.server_address with options.tls's credentials.
  // Errors: a bad option, or a TLS file that is missing or bad (naming it).
  static absl::StatusOr<std::unique_ptr<PolicyClient>> Create(const PolicyClientOptions& options);
  // A client over `channel` (e.g. one with credentials).
  PolicyClient(std::shared_ptr<grpc::Channel> channel, PolicyClientOptions options);

  // The newest version. Errors: the server's status (e.g. NotFound when nothing is published,
  // Unavailable when it cannot be reached), or a verification error.
  absl::StatusOr<FetchedPolicy> FetchLatest();
  // A given version.
  absl::StatusOr<FetchedPolicy> Fetch(uint64_t version);
  // The newest published version number when it is newer than `current_version`, else 0.
  absl::StatusOr<uint64_t> CheckForUpdate(uint64_t current_version);

  // Streams versions newer than `after_version` (the current one first) and calls
  // `on_policy` with each verified version, or with the verification error of a rejected one
  // (the stream goes on). Returns when `on_policy` returns false (OkStatus), when `Cancel()`
  // is called (Cancelled), or when the server ends the stream (its status; Unavailable on
  // server shutdown).
  absl::Status Watch(uint64_t after_version,
                     const std::function<bool(absl::StatusOr<FetchedPolicy>)>& on_policy);
  // Ends a Watch() in progress, from any thread.
  void Cancel();

 private:
  std::unique_ptr<grpc::ClientContext> NewContext(bool with_deadline) const;

  PolicyClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<rpl::v1::PolicyService::Stub> stub_;
  std::mutex mutex_;
  grpc::ClientContext* watch_context_ = nullptr;  // guarded by mutex_
  bool cancelled_ = false;                        // guarded by mutex_
};

// gRPC status → absl::Status, with `what` (e.g. "GetLatestPolicy") prefixed to the message.
absl::Status FromGrpc(const grpc::Status& s, absl::string_view what);

}  // namespace rpl::actor

#endif  // RPL_ACTOR_POLICY_CLIENT_H_
