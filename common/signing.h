// Ed25519 signing keys (OpenSSL 3 EVP): generation, PEM files, signatures and key ids. The
// policy API signs every published policy version with one of these (docs/security.md).
//
// A SigningKey holds a private key (and so its public half); a VerifyingKey only a public key.
// Both are immutable once made and safe to use from any number of threads at once (each call
// makes its own EVP_MD_CTX).
//
// Files: private keys are PKCS#8 PEM ("-----BEGIN PRIVATE KEY-----"), written with mode 0600;
// public keys are SubjectPublicKeyInfo PEM ("-----BEGIN PUBLIC KEY-----"), mode 0644. Every
// error names the file.
#ifndef RPL_COMMON_SIGNING_H_
#define RPL_COMMON_SIGNING_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

typedef struct evp_pkey_st EVP_PKEY;

namespace rpl {

// The file names `rpl keygen` writes into its directory.
inline constexpr char kPrivateKeyFileName[] = "policy_signing_key.pem";
inline constexpr char kPublicKeyFileName[] = "policy_signing_key.pub.pem";
// Bytes of an Ed25519 signature.
inline constexpr size_t kSignatureBytes = 64;

class VerifyingKey {
 public:
  // Reads a public key PEM (or a private key PEM, whose public half is taken). Errors:
  // NotFound when the file is missing, InvalidArgument when it is no Ed25519 key.
  static absl::StatusOr<VerifyingKey> Load(const std::string& path);
  // From the 32 raw public key bytes; InvalidArgument otherwise.
  static absl::StatusOr<VerifyingKey> FromRaw(absl::string_view raw);

  // Writes the public key as PEM (mode 0644, atomically). Internal naming the file on failure.
  absl::Status Save(const std::string& path) const;

  // True when `signature` is a valid Ed25519 signature of `message` under this key.
  bool Verify(absl::string_view message, absl::string_view signature) const;

  // The 32 raw public key bytes.
  const std::string& raw() const { return raw_; }
  // 16 lowercase hex digits: the first 8 bytes of SHA-256 of the raw public key.
  const std::string& key_id() const { return key_id_; }

 private:
  std::shared_ptr<EVP_PKEY> key_;
  std::string raw_;
  std::string key_id_;
  friend class SigningKey;
};

class SigningKey {
 public:
  // A fresh random key. Internal when OpenSSL fails.
  static absl::StatusOr<SigningKey> Generate();
  // Reads a private key PEM. Errors: NotFound when missing, InvalidArgument when it is no
  // Ed25519 private key, PermissionDenied when the file is readable by group or others (a
  // private key must be 0600 or stricter).
  static absl::StatusOr<SigningKey> Load(const std::string& path);

  // Writes the private key as PEM with mode 0600 (atomically: temporary file, fsync, rename).
  absl::Status Save(const std::string& path) const;

  // The 64-byte Ed25519 signature of `message`. Internal when OpenSSL fails.
  absl::StatusOr<std::string> Sign(absl::string_view message) const;

  const VerifyingKey& public_key() const { return public_; }
  const std::string& key_id() const { return public_.key_id(); }

 private:
  static absl::StatusOr<SigningKey> FromPkey(EVP_PKEY* pkey, const std::string& where);
  std::shared_ptr<EVP_PKEY> key_;
  VerifyingKey public_;
};

// Writes a new key pair into `dir` (created when missing) as kPrivateKeyFileName and
// kPublicKeyFileName. With `overwrite` false an existing private key file is an error
// (AlreadyExists naming it). Returns the key.
absl::StatusOr<SigningKey> WriteNewKeyPair(const std::string& dir, bool overwrite = false);

// A set of trusted public keys, by key id.
class TrustedKeys {
 public:
  // Loads every path (public or private key PEM files); the first error is returned.
  static absl::StatusOr<TrustedKeys> Load(const std::vector<std::string>& paths);
  void Add(VerifyingKey key) { keys_.push_back(std::move(key)); }
  // The key with this id; nullptr when none is trusted.
  const VerifyingKey* Find(absl::string_view key_id) const;
  bool empty() const { return keys_.empty(); }
  size_t size() const { return keys_.size(); }

 private:
  std::vector<VerifyingKey> keys_;
};

// Lowercase hex of bytes, and back (InvalidArgument on odd length or a non-hex digit).
std::string HexEncode(absl::string_view bytes);
absl::StatusOr<std::string> HexDecode(absl::string_view hex);

}  // namespace rpl

#endif  // RPL_COMMON_SIGNING_H_
