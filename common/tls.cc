#include "common/tls.h"

#include <grpc/grpc_security_constants.h>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;

std::string Resolve(const std::string& path, const std::string& config_file) {
  if (path.empty() || fs::path(path).is_absolute()) return path;
  const fs::path dir = fs::path(config_file).parent_path();
  return dir.empty() ? path : (dir / path).string();
}

absl::StatusOr<std::string> ReadPemFile(const std::string& what, const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    return absl::NotFoundError(absl::StrCat(what, " ", path, ": no such file"));
  }
  if (fs::is_directory(path, ec)) {
    return absl::InvalidArgumentError(absl::StrCat(what, " ", path, ": is a directory"));
  }
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    return absl::PermissionDeniedError(
        absl::StrCat(what, " ", path, ": cannot be read: ", std::strerror(errno)));
  }
  std::ostringstream ss;
  ss << f.rdbuf();
  std::string text = ss.str();
  if (text.empty()) return absl::InvalidArgumentError(absl::StrCat(what, " ", path, ": is empty"));
  return text;
}

std::string OpensslError() {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return "";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof(buf));
  return absl::StrCat(" (", buf, ")");
}

struct BioDeleter {
  void operator()(BIO* b) const { BIO_free(b); }
};
struct X509Deleter {
  void operator()(X509* x) const { X509_free(x); }
};
struct PkeyDeleter {
  void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); }
};
using BioPtr = std::unique_ptr<BIO, BioDeleter>;
using X509Ptr = std::unique_ptr<X509, X509Deleter>;
using PkeyPtr = std::unique_ptr<EVP_PKEY, PkeyDeleter>;

BioPtr MemBio(const std::string& text) {
  return BioPtr(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())));
}

// The certificates in `pem`, in order; InvalidArgument naming `what` and `path` if none.
absl::StatusOr<std::vector<X509Ptr>> ParseCertificates(const std::string& what,
                                                       const std::string& path,
                                                       const std::string& pem) {
  std::vector<X509Ptr> out;
  BioPtr bio = MemBio(pem);
  while (true) {
    X509* x = PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr);
    if (x == nullptr) break;
    out.emplace_back(x);
  }
  ERR_clear_error();  // the end of the input reads as an error
  if (out.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, " ", path, ": not a PEM certificate (expected '-----BEGIN CERTIFICATE-----')"));
  }
  return out;
}

std::vector<std::string> UriSans(X509* cert) {
  std::vector<std::string> out;
  auto* names = static_cast<GENERAL_NAMES*>(
      X509_get_ext_d2i(cert, NID_subject_alt_name, nullptr, nullptr));
  if (names == nullptr) return out;
  for (int i = 0; i < sk_GENERAL_NAME_num(names); ++i) {
    const GENERAL_NAME* n = sk_GENERAL_NAME_value(names, i);
    if (n->type != GEN_URI) continue;
    const ASN1_IA5STRING* s = n->d.uniformResourceIdentifier;
    out.emplace_back(reinterpret_cast<const char*>(ASN1_STRING_get0_data(s)),
                     ASN1_STRING_length(s));
  }
  GENERAL_NAMES_free(names);
  return out;
}

bool ValidPart(absl::string_view p) {
  if (p.empty() || p.size() > 64) return false;
  for (char c : p) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-')) {
      return false;
    }
  }
  return true;
}

constexpr char kUriPrefix[] = "spiffe://rpl/";

}  // namespace

absl::Status TlsConfig::Validate(const std::string& prefix) const {
  auto bad = [&](const std::string& field, const std::string& msg) {
    return absl::InvalidArgumentError(absl::StrCat(prefix, ".", field, " ", msg));
  };
  if (insecure) {
    const std::pair<const char*, const std::string*> fields[] = {
        {"ca", &ca_file},
        {"cert", &cert_file},
        {"key", &key_file},
        {"client_cert", &client_cert_file},
        {"client_key", &client_key_file},
        {"server_name", &server_name}};
    for (const auto& [name, value] : fields) {
      if (!value->empty()) {
        return bad(name, absl::StrCat("('", *value, "') is set with ", prefix,
                                      ".insecure true: choose one"));
      }
    }
    return absl::OkStatus();
  }
  if (unset() && client_cert_file.empty() && client_key_file.empty()) return absl::OkStatus();
  if (ca_file.empty()) return bad("ca", "is required (the fleet CA certificate, PEM)");
  if (cert_file.empty()) return bad("cert", "is required (this process's certificate, PEM)");
  if (key_file.empty()) return bad("key", "is required (the private key of tls.cert, PEM)");
  if (client_cert_file.empty() != client_key_file.empty()) {
    return bad(client_cert_file.empty() ? "client_cert" : "client_key",
               "is required with the other of client_cert / client_key");
  }
  return absl::OkStatus();
}

void ReadTlsConfig(YamlSection section, const std::string& config_file, TlsConfig* out) {
  section.Read("insecure", &out->insecure);
  section.Read("ca", &out->ca_file);
  section.Read("cert", &out->cert_file);
  section.Read("key", &out->key_file);
  section.Read("client_cert", &out->client_cert_file);
  section.Read("client_key", &out->client_key_file);
  section.Read("server_name", &out->server_name);
  for (std::string* p : {&out->ca_file, &out->cert_file, &out->key_file,
                         &out->client_cert_file, &out->client_key_file}) {
    *p = Resolve(*p, config_file);
  }
}

absl::StatusOr<TlsMaterial> LoadTlsMaterial(const std::string& ca_file,
                                            const std::string& cert_file,
                                            const std::string& key_file) {
  TlsMaterial m;
  auto ca = ReadPemFile("CA certificate", ca_file);
  if (!ca.ok()) return ca.status();
  m.ca_pem = *std::move(ca);
  if (auto certs = ParseCertificates("CA certificate", ca_file, m.ca_pem); !certs.ok()) {
    return certs.status();
  }
  auto cert = ReadPemFile("certificate", cert_file);
  if (!cert.ok()) return cert.status();
  m.cert_pem = *std::move(cert);
  auto chain = ParseCertificates("certificate", cert_file, m.cert_pem);
  if (!chain.ok()) return chain.status();
  auto key = ReadPemFile("private key", key_file);
  if (!key.ok()) return key.status();
  m.key_pem = *std::move(key);
  BioPtr bio = MemBio(m.key_pem);
  PkeyPtr pkey(PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr));
  if (pkey == nullptr) {
    const std::string detail = OpensslError();
    return absl::InvalidArgumentError(absl::StrCat(
        "private key ", key_file,
        ": not a PEM private key (expected '-----BEGIN PRIVATE KEY-----', unencrypted)", detail));
  }
  if (X509_check_private_key(chain->front().get(), pkey.get()) != 1) {
    ERR_clear_error();
    return absl::InvalidArgumentError(absl::StrCat("private key ", key_file,
                                                   ": does not belong to the certificate ",
                                                   cert_file));
  }
  return m;
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const TlsConfig& config) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (!config.enabled()) return grpc::InsecureServerCredentials();
  auto m = LoadTlsMaterial(config.ca_file, config.cert_file, config.key_file);
  if (!m.ok()) return m.status();
  grpc::SslServerCredentialsOptions opts(
      GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  opts.pem_root_certs = m->ca_pem;
  opts.pem_key_cert_pairs.push_back({m->key_pem, m->cert_pem});
  return grpc::SslServerCredentials(opts);
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const TlsConfig& config, grpc::ChannelArguments* args) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (!config.enabled()) return grpc::InsecureChannelCredentials();
  const bool own_client = !config.client_cert_file.empty();
  auto m = LoadTlsMaterial(config.ca_file, own_client ? config.client_cert_file : config.cert_file,
                           own_client ? config.client_key_file : config.key_file);
  if (!m.ok()) return m.status();
  grpc::SslCredentialsOptions opts;
  opts.pem_root_certs = m->ca_pem;
  opts.pem_private_key = m->key_pem;
  opts.pem_cert_chain = m->cert_pem;
  if (!config.server_name.empty() && args != nullptr) {
    args->SetSslTargetNameOverride(config.server_name);
  }
  return grpc::SslCredentials(opts);
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& address,
                                                           const TlsConfig& config,
                                                           grpc::ChannelArguments args) {
  auto creds = MakeChannelCredentials(config, &args);
  if (!creds.ok()) return creds.status();
  return grpc::CreateCustomChannel(address, *creds, args);
}

absl::Status CheckTlsFiles(const TlsConfig& config) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (!config.enabled()) return absl::OkStatus();
  if (auto m = LoadTlsMaterial(config.ca_file, config.cert_file, config.key_file); !m.ok()) {
    return m.status();
  }
  if (!config.client_cert_file.empty()) {
    if (auto m = LoadTlsMaterial(config.ca_file, config.client_cert_file, config.client_key_file);
        !m.ok()) {
      return m.status();
    }
  }
  return absl::OkStatus();
}

std::string TlsSummary(const TlsConfig& config) {
  if (config.enabled()) {
    return absl::StrCat("TLS (ca ", config.ca_file, ", cert ", config.cert_file, ")");
  }
  if (config.insecure) return "plaintext (tls.insecure)";
  return "plaintext (no tls section: set tls.ca/cert/key, or tls.insecure: true)";
}

absl::StatusOr<PeerIdentity> ParseIdentityUri(const std::string& uri) {
  auto bad = [&](const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat(
        "identity URI '", uri, "' ", why, " (expected spiffe://rpl/<fleet>/<role>/<id>)"));
  };
  if (!absl::StartsWith(uri, kUriPrefix)) return bad("does not start with spiffe://rpl/");
  std::vector<std::string> parts =
      absl::StrSplit(absl::string_view(uri).substr(sizeof(kUriPrefix) - 1), '/');
  if (parts.size() != 3) return bad("does not have three parts after spiffe://rpl/");
  for (const auto& p : parts) {
    if (!ValidPart(p)) {
      return bad(absl::StrCat("has a bad part '", p,
                              "' (1..64 bytes of letters, digits, '_', '.', '-')"));
    }
  }
  return PeerIdentity{parts[0], parts[1], parts[2]};
}

std::string IdentityUri(const PeerIdentity& id) {
  return absl::StrCat(kUriPrefix, id.fleet, "/", id.role, "/", id.id);
}

absl::StatusOr<PeerIdentity> CertificateIdentity(const std::string& cert_pem) {
  BioPtr bio = MemBio(cert_pem);
  X509Ptr cert(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr));
  ERR_clear_error();
  if (cert == nullptr) return absl::InvalidArgumentError("not a PEM certificate");
  for (const std::string& u : UriSans(cert.get())) {
    if (auto id = ParseIdentityUri(u); id.ok()) return *id;
  }
  return absl::NotFoundError("the certificate carries no spiffe://rpl/<fleet>/<role>/<id> URI");
}

absl::StatusOr<PeerIdentity> PeerIdentityOf(const grpc::AuthContext& auth) {
  if (!auth.IsPeerAuthenticated()) {
    return absl::PermissionDeniedError(
        "the peer presented no verified client certificate (TLS with a client certificate of "
        "the fleet CA is required)");
  }
  std::vector<std::string> uris;
  for (const char* name : {GRPC_PEER_URI_PROPERTY_NAME, GRPC_X509_SAN_PROPERTY_NAME}) {
    for (const grpc::string_ref& v : auth.FindPropertyValues(name)) {
      uris.emplace_back(v.data(), v.size());
    }
  }
  // Read the certificate itself too: which SAN properties gRPC fills differs by version.
  for (const grpc::string_ref& v : auth.FindPropertyValues(GRPC_X509_PEM_CERT_PROPERTY_NAME)) {
    BioPtr bio = MemBio(std::string(v.data(), v.size()));
    X509Ptr cert(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr));
    ERR_clear_error();
    if (cert != nullptr) {
      for (std::string& u : UriSans(cert.get())) uris.push_back(std::move(u));
    }
  }
  for (const std::string& u : uris) {
    if (!absl::StartsWith(u, kUriPrefix)) continue;
    if (auto id = ParseIdentityUri(u); id.ok()) return *id;
  }
  std::string cn;
  for (const grpc::string_ref& v : auth.FindPropertyValues(GRPC_X509_CN_PROPERTY_NAME)) {
    cn.assign(v.data(), v.size());
  }
  return absl::PermissionDeniedError(absl::StrCat(
      "the client certificate", cn.empty() ? "" : absl::StrCat(" (CN ", cn, ")"),
      " carries no rpl identity: a URI subject alternative name "
      "spiffe://rpl/<fleet>/<role>/<id> is required"));
}

}  // namespace rpl
