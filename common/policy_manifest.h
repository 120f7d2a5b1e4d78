// The signed manifest of a published policy version: what a vehicle checks before it applies
// a policy (docs/security.md, "Signed policies").
//
// The learner signs CanonicalManifestBytes(manifest) with Ed25519; the vehicle rebuilds the same
// bytes from the PolicyVersion message it received and verifies the signature under a trusted
// key. The bytes are this project's own canonical encoding, never a protobuf serialization
// (which is not canonical): a domain-separation line, then one "key=value" line per field in a
// fixed order, strings length-prefixed ("key_id=16:0123456789abcdef"), integers in decimal,
// booleans 0/1, layer sizes comma-separated. Any change of any field changes the bytes.
#ifndef RPL_COMMON_POLICY_MANIFEST_H_
#define RPL_COMMON_POLICY_MANIFEST_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/signing.h"

namespace rpl {

// The first line of the signed bytes: no other signed message of this project starts so.
inline constexpr char kManifestDomain[] = "rpl-powertrain policy manifest v1";

struct PolicyManifest {
  uint64_t version = 0;             // the publication number (rollbacks get a new one)
  int64_t create_time_unix_ms = 0;  // publication time
  std::string agent_kind;           // "rl" or "rpl"
  std::vector<int64_t> layer_sizes;
  std::string weights_sha256;  // 64 lowercase hex digits
  uint64_t weights_size_bytes = 0;
  bool residual_active = false;
  // A rollback re-publishes the weights of an earlier version under this new version number.
  bool rollback = false;
  uint64_t rollback_to_version = 0;  // 0 unless rollback
  std::string key_id;                // of the signing key (VerifyingKey::key_id)
};

// The bytes that are signed.
std::string CanonicalManifestBytes(const PolicyManifest& m);

// Signs the manifest with `key` (sets m->key_id first) and returns the signature.
absl::StatusOr<std::string> SignManifest(const SigningKey& key, PolicyManifest* m);

// Why a manifest's signature does not verify.
enum class SignatureCheck {
  kOk,
  kUnsigned,     // no signature at all
  kUnknownKey,   // signed by a key id that is not trusted
  kBadSignature  // a signature that does not verify (tampered manifest, wrong key, garbage)
};

// Checks `signature` over `m` under the key of m.key_id among `trusted`.
SignatureCheck CheckManifestSignature(const TrustedKeys& trusted, const PolicyManifest& m,
                                      const std::string& signature);

}  // namespace rpl

#endif  // RPL_COMMON_POLICY_MANIFEST_H_
