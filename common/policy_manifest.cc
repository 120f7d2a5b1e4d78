#include "common/policy_manifest.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace rpl {
namespace {

void AddString(std::string* out, const char* key, const std::string& value) {
  absl::StrAppend(out, key, "=", value.size(), ":", value, "\n");
}

}  // namespace

std::string CanonicalManifestBytes(const PolicyManifest& m) {
  std::string out = absl::StrCat(kManifestDomain, "\n");
  absl::StrAppend(&out, "version=", m.version, "\n");
  absl::StrAppend(&out, "create_time_unix_ms=", m.create_time_unix_ms, "\n");
  AddString(&out, "agent_kind", m.agent_kind);
  absl::StrAppend(&out, "layer_sizes=", absl::StrJoin(m.layer_sizes, ","), "\n");
  AddString(&out, "weights_sha256", m.weights_sha256);
  absl::StrAppend(&out, "weights_size_bytes=", m.weights_size_bytes, "\n");
  absl::StrAppend(&out, "residual_active=", m.residual_active ? 1 : 0, "\n");
  absl::StrAppend(&out, "rollback=", m.rollback ? 1 : 0, "\n");
  absl::StrAppend(&out, "rollback_to_version=", m.rollback_to_version, "\n");
  AddString(&out, "key_id", m.key_id);
  return out;
}

absl::StatusOr<std::string> SignManifest(const SigningKey& key, PolicyManifest* m) {
  m->key_id = key.key_id();
  return key.Sign(CanonicalManifestBytes(*m));
}

SignatureCheck CheckManifestSignature(const TrustedKeys& trusted, const PolicyManifest& m,
                                      const std::string& signature) {
  if (signature.empty() && m.key_id.empty()) return SignatureCheck::kUnsigned;
  const VerifyingKey* k = trusted.Find(m.key_id);
  if (k == nullptr) return SignatureCheck::kUnknownKey;
  return k->Verify(CanonicalManifestBytes(m), signature) ? SignatureCheck::kOk
                                                         : SignatureCheck::kBadSignature;
}

}  // namespace rpl
