#include "common/signing.h"

#include <fcntl.h>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/atomic_file.h"
#include "common/sha256.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;

// The newest OpenSSL error as text (and the queue cleared).
std::string OpenSslError() {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return "unknown OpenSSL error";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  return buf;
}

std::shared_ptr<EVP_PKEY> Own(EVP_PKEY* k) { return std::shared_ptr<EVP_PKEY>(k, EVP_PKEY_free); }

std::string KeyIdOf(absl::string_view raw) { return Sha256Hex(raw).substr(0, 16); }

}  // namespace

std::string HexEncode(absl::string_view bytes) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out(2 * bytes.size(), '0');
  for (size_t i = 0; i < bytes.size(); ++i) {
    const auto b = static_cast<unsigned char>(bytes[i]);
    out[2 * i] = kHex[b >> 4];
    out[2 * i + 1] = kHex[b & 15];
  }
  return out;
}

absl::StatusOr<std::string> HexDecode(absl::string_view hex) {
  if (hex.size() % 2 != 0) return absl::InvalidArgumentError("odd number of hex digits");
  auto nibble = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  std::string out(hex.size() / 2, '\0');
  for (size_t i = 0; i < out.size(); ++i) {
    const int hi = nibble(hex[2 * i]), lo = nibble(hex[2 * i + 1]);
    if (hi < 0 || lo < 0) return absl::InvalidArgumentError("not a hex digit");
    out[i] = static_cast<char>(hi << 4 | lo);
  }
  return out;
}

absl::StatusOr<VerifyingKey> VerifyingKey::FromRaw(absl::string_view raw) {
  if (raw.size() != 32) {
    return absl::InvalidArgumentError(
        absl::StrCat("an Ed25519 public key has 32 bytes, not ", raw.size()));
  }
  EVP_PKEY* k = EVP_PKEY_new_raw_public_key(
      EVP_PKEY_ED25519, nullptr, reinterpret_cast<const unsigned char*>(raw.data()), raw.size());
  if (k == nullptr) return absl::InvalidArgumentError(OpenSslError());
  VerifyingKey v;
  v.key_ = Own(k);
  v.raw_ = std::string(raw);
  v.key_id_ = KeyIdOf(raw);
  return v;
}

absl::StatusOr<VerifyingKey> VerifyingKey::Load(const std::string& path) {
  auto pem = ReadFileToString(path, "public key");
  if (!pem.ok()) return pem.status();
  std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new_mem_buf(pem->data(), pem->size()),
                                                BIO_free);
  EVP_PKEY* k = nullptr;
  if (pem->find("PRIVATE KEY") != std::string::npos) {
    k = PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr);
  } else {
    k = PEM_read_bio_PUBKEY(bio.get(), nullptr, nullptr, nullptr);
  }
  if (k == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("public key ", path, ": not a PEM key: ", OpenSslError()));
  }
  auto owned = Own(k);
  if (EVP_PKEY_get_id(k) != EVP_PKEY_ED25519) {
    return absl::InvalidArgumentError(absl::StrCat("public key ", path, ": not an Ed25519 key (",
                                                   EVP_PKEY_get0_type_name(k), ")"));
  }
  unsigned char raw[32];
  size_t len = sizeof raw;
  if (EVP_PKEY_get_raw_public_key(k, raw, &len) != 1 || len != 32) {
    return absl::InvalidArgumentError(
        absl::StrCat("public key ", path, ": cannot read the raw key: ", OpenSslError()));
  }
  return FromRaw(absl::string_view(reinterpret_cast<const char*>(raw), len));
}

absl::Status VerifyingKey::Save(const std::string& path) const {
  std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new(BIO_s_mem()), BIO_free);
  if (!bio || PEM_write_bio_PUBKEY(bio.get(), key_.get()) != 1) {
    return absl::InternalError(
        absl::StrCat(path, ": cannot encode the public key: ", OpenSslError()));
  }
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return WriteFileAtomically(path, absl::string_view(data, static_cast<size_t>(n)), 0644);
}

bool VerifyingKey::Verify(absl::string_view message, absl::string_view signature) const {
  if (key_ == nullptr || signature.size() != kSignatureBytes) return false;
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(), EVP_MD_CTX_free);
  if (!ctx || EVP_DigestVerifyInit(ctx.get(), nullptr, nullptr, nullptr, key_.get()) != 1) {
    ERR_clear_error();
    return false;
  }
  const int ok = EVP_DigestVerify(
      ctx.get(), reinterpret_cast<const unsigned char*>(signature.data()), signature.size(),
      reinterpret_cast<const unsigned char*>(message.data()), message.size());
  ERR_clear_error();
  return ok == 1;
}

absl::StatusOr<SigningKey> SigningKey::FromPkey(EVP_PKEY* pkey, const std::string& where) {
  SigningKey s;
  s.key_ = Own(pkey);
  unsigned char raw[32];
  size_t len = sizeof raw;
  if (EVP_PKEY_get_raw_public_key(pkey, raw, &len) != 1 || len != 32) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": cannot read the public key: ", OpenSslError()));
  }
  auto pub = VerifyingKey::FromRaw(absl::string_view(reinterpret_cast<const char*>(raw), len));
  if (!pub.ok())
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", pub.status().message()));
  s.public_ = *std::move(pub);
  return s;
}

absl::StatusOr<SigningKey> SigningKey::Generate() {
  EVP_PKEY* k = EVP_PKEY_Q_keygen(nullptr, nullptr, "ED25519");
  if (k == nullptr) return absl::InternalError(absl::StrCat("keygen: ", OpenSslError()));
  return FromPkey(k, "new key");
}

absl::StatusOr<SigningKey> SigningKey::Load(const std::string& path) {
  auto pem = ReadFileToString(path, "private key");
  if (!pem.ok()) return pem.status();
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && (st.st_mode & 077) != 0) {
    return absl::PermissionDeniedError(
        absl::StrCat("private key ", path, ": readable by group or others (mode ",
                     absl::StrFormat("%04o", st.st_mode & 07777), "); chmod 600 it"));
  }
  std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new_mem_buf(pem->data(), pem->size()),
                                                BIO_free);
  EVP_PKEY* k = PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr);
  if (k == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("private key ", path, ": not a PEM private key: ", OpenSslError()));
  }
  if (EVP_PKEY_get_id(k) != EVP_PKEY_ED25519) {
    const std::string type = EVP_PKEY_get0_type_name(k);
    EVP_PKEY_free(k);
    return absl::InvalidArgumentError(
        absl::StrCat("private key ", path, ": not an Ed25519 key (", type, ")"));
  }
  return FromPkey(k, absl::StrCat("private key ", path));
}

absl::Status SigningKey::Save(const std::string& path) const {
  std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new(BIO_s_mem()), BIO_free);
  if (!bio ||
      PEM_write_bio_PrivateKey(bio.get(), key_.get(), nullptr, nullptr, 0, nullptr, nullptr) != 1) {
    return absl::InternalError(
        absl::StrCat(path, ": cannot encode the private key: ", OpenSslError()));
  }
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return WriteFileAtomically(path, absl::string_view(data, static_cast<size_t>(n)), 0600);
}

absl::StatusOr<std::string> SigningKey::Sign(absl::string_view message) const {
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(), EVP_MD_CTX_free);
  if (!ctx || EVP_DigestSignInit(ctx.get(), nullptr, nullptr, nullptr, key_.get()) != 1) {
    return absl::InternalError(absl::StrCat("sign: ", OpenSslError()));
  }
  std::string sig(kSignatureBytes, '\0');
  size_t len = sig.size();
  if (EVP_DigestSign(ctx.get(), reinterpret_cast<unsigned char*>(sig.data()), &len,
                     reinterpret_cast<const unsigned char*>(message.data()), message.size()) != 1 ||
      len != kSignatureBytes) {
    return absl::InternalError(absl::StrCat("sign: ", OpenSslError()));
  }
  return sig;
}

absl::StatusOr<SigningKey> WriteNewKeyPair(const std::string& dir, bool overwrite) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat(dir, ": cannot create: ", ec.message()));
  const std::string priv = (fs::path(dir) / kPrivateKeyFileName).string();
  const std::string pub = (fs::path(dir) / kPublicKeyFileName).string();
  if (!overwrite && fs::exists(priv, ec)) {
    return absl::AlreadyExistsError(
        absl::StrCat(priv, " already exists (not overwritten; remove it to make a new key)"));
  }
  auto key = SigningKey::Generate();
  if (!key.ok()) return key.status();
  if (absl::Status s = key->Save(priv); !s.ok()) return s;
  if (absl::Status s = key->public_key().Save(pub); !s.ok()) return s;
  return key;
}

absl::StatusOr<TrustedKeys> TrustedKeys::Load(const std::vector<std::string>& paths) {
  TrustedKeys t;
  for (const std::string& p : paths) {
    auto k = VerifyingKey::Load(p);
    if (!k.ok()) return k.status();
    t.Add(*std::move(k));
  }
  return t;
}

const VerifyingKey* TrustedKeys::Find(absl::string_view key_id) const {
  for (const VerifyingKey& k : keys_) {
    if (k.key_id() == key_id) return &k;
  }
  return nullptr;
}

}  // namespace rpl
