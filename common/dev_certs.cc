#include "common/dev_certs.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <openssl/bn.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <memory>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/atomic_file.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;

struct X509Deleter {
  void operator()(X509* x) const { X509_free(x); }
};
struct PkeyDeleter {
  void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); }
};
struct BioDeleter {
  void operator()(BIO* b) const { BIO_free(b); }
};
using X509Ptr = std::unique_ptr<X509, X509Deleter>;
using PkeyPtr = std::unique_ptr<EVP_PKEY, PkeyDeleter>;
using BioPtr = std::unique_ptr<BIO, BioDeleter>;

absl::Status SslError(const std::string& what) {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  char buf[256] = "unknown error";
  if (e != 0) ERR_error_string_n(e, buf, sizeof(buf));
  return absl::InternalError(absl::StrCat(what, ": ", buf));
}

bool ValidPart(const std::string& p) {
  if (p.empty() || p.size() > 64) return false;
  for (char c : p) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-')) {
      return false;
    }
  }
  return true;
}

absl::StatusOr<PkeyPtr> NewKey() {
  PkeyPtr key(EVP_EC_gen("P-256"));
  if (key == nullptr) return SslError("EC key generation");
  return key;
}

absl::Status AddExt(X509* cert, X509* issuer, int nid, const std::string& value) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, issuer, cert, nullptr, nullptr, 0);
  X509_EXTENSION* ext = X509V3_EXT_conf_nid(nullptr, &ctx, nid, value.c_str());
  if (ext == nullptr) return SslError(absl::StrCat("extension ", OBJ_nid2sn(nid), " ", value));
  const int ok = X509_add_ext(cert, ext, -1);
  X509_EXTENSION_free(ext);
  if (ok != 1) return SslError("X509_add_ext");
  return absl::OkStatus();
}

struct CertSpec {
  std::string common_name;
  std::string organization;
  bool is_ca = false;
  std::string subject_alt_names;  // "DNS:a,IP:1.2.3.4,URI:..." or empty
  int validity_days = 365;
};

// A certificate for `key` signed by `issuer_key` (`issuer` null: self-signed).
absl::StatusOr<X509Ptr> MakeCert(const CertSpec& spec, EVP_PKEY* key, X509* issuer,
                                 EVP_PKEY* issuer_key) {
  X509Ptr cert(X509_new());
  if (cert == nullptr) return SslError("X509_new");
  X509_set_version(cert.get(), 2);  // v3
  {
    std::unique_ptr<BIGNUM, decltype(&BN_free)> bn(BN_new(), BN_free);
    if (bn == nullptr || BN_rand(bn.get(), 127, BN_RAND_TOP_ANY, BN_RAND_BOTTOM_ANY) != 1 ||
        BN_to_ASN1_INTEGER(bn.get(), X509_get_serialNumber(cert.get())) == nullptr) {
      return SslError("serial number");
    }
  }
  X509_gmtime_adj(X509_getm_notBefore(cert.get()), -3600);
  X509_gmtime_adj(X509_getm_notAfter(cert.get()), static_cast<long>(spec.validity_days) * 86400);
  X509_NAME* name = X509_get_subject_name(cert.get());
  auto add_name = [&](const char* field, const std::string& value) {
    return X509_NAME_add_entry_by_txt(name, field, MBSTRING_UTF8,
                                      reinterpret_cast<const unsigned char*>(value.c_str()), -1,
                                      -1, 0) == 1;
  };
  if ((!spec.organization.empty() && !add_name("O", spec.organization)) ||
      !add_name("CN", spec.common_name)) {
    return SslError("subject name");
  }
  X509_set_issuer_name(cert.get(),
                       issuer != nullptr ? X509_get_subject_name(issuer) : name);
  if (X509_set_pubkey(cert.get(), key) != 1) return SslError("X509_set_pubkey");
  X509* issuer_cert = issuer != nullptr ? issuer : cert.get();
  if (spec.is_ca) {
    if (auto s = AddExt(cert.get(), issuer_cert, NID_basic_constraints, "critical,CA:TRUE");
        !s.ok())
      return s;
    if (auto s = AddExt(cert.get(), issuer_cert, NID_key_usage, "critical,keyCertSign,cRLSign");
        !s.ok())
      return s;
  } else {
    if (auto s = AddExt(cert.get(), issuer_cert, NID_basic_constraints, "critical,CA:FALSE");
        !s.ok())
      return s;
    if (auto s = AddExt(cert.get(), issuer_cert, NID_key_usage,
                        "critical,digitalSignature,keyAgreement");
        !s.ok())
      return s;
  }
  if (auto s = AddExt(cert.get(), issuer_cert, NID_subject_key_identifier, "hash"); !s.ok()) {
    return s;
  }
  if (issuer != nullptr) {
    if (auto s = AddExt(cert.get(), issuer_cert, NID_authority_key_identifier, "keyid:always");
        !s.ok())
      return s;
  }
  if (!spec.subject_alt_names.empty()) {
    if (auto s = AddExt(cert.get(), issuer_cert, NID_subject_alt_name, spec.subject_alt_names);
        !s.ok())
      return s;
  }
  if (X509_sign(cert.get(), issuer_key, EVP_sha256()) <= 0) return SslError("X509_sign");
  return cert;
}

absl::StatusOr<std::string> CertPem(X509* cert) {
  BioPtr bio(BIO_new(BIO_s_mem()));
  if (bio == nullptr || PEM_write_bio_X509(bio.get(), cert) != 1) return SslError("PEM cert");
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return std::string(data, n);
}

absl::StatusOr<std::string> KeyPem(EVP_PKEY* key) {
  BioPtr bio(BIO_new(BIO_s_mem()));
  if (bio == nullptr ||
      PEM_write_bio_PrivateKey(bio.get(), key, nullptr, nullptr, 0, nullptr, nullptr) != 1) {
    return SslError("PEM key");
  }
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return std::string(data, n);
}

absl::Status WritePair(const fs::path& dir, const std::string& name, X509* cert, EVP_PKEY* key) {
  auto cert_pem = CertPem(cert);
  if (!cert_pem.ok()) return cert_pem.status();
  auto key_pem = KeyPem(key);
  if (!key_pem.ok()) return key_pem.status();
  // The key first: a certificate on disk always has its key beside it.
  if (auto s = WriteFileAtomically((dir / (name + ".key")).string(), *key_pem, 0600); !s.ok())
    return s;
  return WriteFileAtomically((dir / (name + ".crt")).string(), *cert_pem, 0644);
}

// A new key and a certificate for it signed by the CA, written as dir/<name>.{crt,key}.
absl::Status Issue(const fs::path& dir, const std::string& name, const CertSpec& spec, X509* ca,
                   EVP_PKEY* ca_key) {
  auto key = NewKey();
  if (!key.ok()) return key.status();
  auto cert = MakeCert(spec, key->get(), ca, ca_key);
  if (!cert.ok()) return cert.status();
  return WritePair(dir, name, cert->get(), key->get());
}

CertSpec ClientSpec(const PeerIdentity& id, int days) {
  CertSpec s;
  s.common_name = id.id;
  s.organization = id.fleet;
  if (!id.role.empty()) s.subject_alt_names = "URI:" + IdentityUri(id);
  s.validity_days = days;
  return s;
}

}  // namespace

absl::Status DevCertsOptions::Validate() const {
  if (out_dir.empty()) return absl::InvalidArgumentError("out_dir is empty");
  if (!ValidPart(fleet)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "fleet '", fleet, "' has to be 1..64 bytes of letters, digits, '_', '.', '-'"));
  }
  for (const std::string& id : actor_ids) {
    if (!ValidPart(id)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "actor id '", id, "' has to be 1..64 bytes of letters, digits, '_', '.', '-'"));
    }
  }
  for (const std::string& d : dns_names) {
    if (d.empty() || d.find_first_of(", ") != std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat("dns name '", d, "' is not valid"));
    }
  }
  for (const std::string& ip : ip_addresses) {
    unsigned char buf[16];
    if (inet_pton(AF_INET, ip.c_str(), buf) != 1 && inet_pton(AF_INET6, ip.c_str(), buf) != 1) {
      return absl::InvalidArgumentError(absl::StrCat("ip address '", ip, "' is not valid"));
    }
  }
  if (validity_days < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("validity_days (", validity_days, ") has to be >= 1"));
  }
  return absl::OkStatus();
}

absl::Status WriteDevCerts(const DevCertsOptions& o) {
  if (auto s = o.Validate(); !s.ok()) return s;
  const fs::path dir(o.out_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat("cannot create ", dir.string(), ": ", ec.message()));
  }
  if (!o.overwrite && fs::exists(dir / "ca.key", ec)) {
    return absl::FailedPreconditionError(
        absl::StrCat((dir / "ca.key").string(),
                     " exists already: not replacing a fleet CA (use --force to rewrite)"));
  }
  auto ca_key = NewKey();
  if (!ca_key.ok()) return ca_key.status();
  CertSpec ca_spec;
  ca_spec.common_name = "rpl fleet CA " + o.fleet;
  ca_spec.organization = o.fleet;
  ca_spec.is_ca = true;
  ca_spec.validity_days = o.validity_days;
  auto ca = MakeCert(ca_spec, ca_key->get(), nullptr, ca_key->get());
  if (!ca.ok()) return ca.status();
  if (auto s = WritePair(dir, "ca", ca->get(), ca_key->get()); !s.ok()) return s;

  std::vector<std::string> sans = {"DNS:localhost", "DNS:rpl-replay", "DNS:rpl-learner"};
  for (const auto& d : o.dns_names) sans.push_back("DNS:" + d);
  sans.push_back("IP:127.0.0.1");
  sans.push_back("IP:::1");
  for (const auto& ip : o.ip_addresses) sans.push_back("IP:" + ip);
  sans.push_back("URI:" + IdentityUri({o.fleet, "server", "server"}));
  CertSpec server;
  server.common_name = "server";
  server.organization = o.fleet;
  server.subject_alt_names = absl::StrJoin(sans, ",");
  server.validity_days = o.validity_days;
  if (auto s = Issue(dir, "server", server, ca->get(), ca_key->get()); !s.ok()) return s;
  if (auto s = Issue(dir, "learner", ClientSpec({o.fleet, "learner", "learner"}, o.validity_days),
                     ca->get(), ca_key->get());
      !s.ok())
    return s;
  if (auto s = Issue(dir, "operator",
                     ClientSpec({o.fleet, "operator", "operator"}, o.validity_days), ca->get(),
                     ca_key->get());
      !s.ok())
    return s;
  for (const std::string& id : o.actor_ids) {
    if (auto s = Issue(dir, "actor-" + id, ClientSpec({o.fleet, "actor", id}, o.validity_days),
                       ca->get(), ca_key->get());
        !s.ok())
      return s;
  }
  return absl::OkStatus();
}

absl::Status IssueClientCert(const std::string& dir, const std::string& name,
                             const PeerIdentity& identity, int validity_days) {
  const fs::path d(dir);
  auto m = LoadTlsMaterial((d / "ca.crt").string(), (d / "ca.crt").string(),
                           (d / "ca.key").string());
  if (!m.ok()) return m.status();
  BioPtr cb(BIO_new_mem_buf(m->cert_pem.data(), static_cast<int>(m->cert_pem.size())));
  X509Ptr ca(PEM_read_bio_X509(cb.get(), nullptr, nullptr, nullptr));
  BioPtr kb(BIO_new_mem_buf(m->key_pem.data(), static_cast<int>(m->key_pem.size())));
  PkeyPtr ca_key(PEM_read_bio_PrivateKey(kb.get(), nullptr, nullptr, nullptr));
  if (ca == nullptr || ca_key == nullptr) return SslError("reading the CA");
  PeerIdentity id = identity;
  if (id.id.empty()) id.id = name;
  return Issue(d, name, ClientSpec(id, validity_days), ca.get(), ca_key.get());
}

TlsConfig DevTlsConfig(const std::string& dir, const std::string& name) {
  const fs::path d = fs::absolute(dir);
  TlsConfig c;
  c.ca_file = (d / "ca.crt").string();
  c.cert_file = (d / (name + ".crt")).string();
  c.key_file = (d / (name + ".key")).string();
  return c;
}

}  // namespace rpl
