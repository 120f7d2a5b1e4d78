// Transport security for every gRPC endpoint: PEM files loaded and checked, server and channel
// credentials built from them, and the rpl identity a peer's certificate carries.
//
// The fleet's trust model (docs/security.md, "Transport security"): one fleet CA signs every
// certificate. Servers (rpl-replay, rpl-learner) present a server certificate and require a
// client certificate that the fleet CA signed (mutual TLS). Clients verify the server's
// certificate against the same CA and present their own. A client certificate names its holder
// with one URI subject alternative name
//
//   spiffe://rpl/<fleet>/<role>/<id>      e.g. spiffe://rpl/fleet-a/actor/a0
//
// (role: actor, learner or operator; id: the actor id for actors) and repeats <id> as the
// subject CN and <fleet> as the subject O for people reading it with `openssl x509 -text`.
//
// Not thread-safe where noted; the free functions are.
#ifndef RPL_COMMON_TLS_H_
#define RPL_COMMON_TLS_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/yaml_config.h"
#include "grpcpp/grpcpp.h"

namespace rpl {

// The `tls:` section of learner.yaml, replay.yaml and actor.yaml. Paths are file names of PEM
// files; relative ones are resolved against the directory of the config file that names them.
struct TlsConfig {
  // true: plaintext gRPC, deliberately (no other key may be set). Default false.
  bool insecure = false;
  // The fleet CA's certificate(s): verifies the peer. Required unless insecure.
  std::string ca_file;
  // This process's certificate and its private key. For a server: the certificate it presents
  // (a server certificate naming the host clients dial); for a client: its client certificate.
  std::string cert_file;
  std::string key_file;
  // The learner only: the client certificate and key it presents to the replay service.
  // Empty: cert_file / key_file.
  std::string client_cert_file;
  std::string client_key_file;
  // A client only: the name the server's certificate has to carry, when it is not the host
  // part of the address dialled (e.g. dialling 10.0.0.5:50051 for a certificate of
  // "replay"). Empty: the address's host.
  std::string server_name;

  // True when a tls section asks for TLS (ca, cert and key set, insecure false).
  bool enabled() const { return !insecure && !ca_file.empty(); }
  // True when neither TLS nor insecure was configured: plaintext, with a warning.
  bool unset() const { return !insecure && ca_file.empty() && cert_file.empty() && key_file.empty(); }
  // InvalidArgument naming the field ("tls.key is required with tls.cert"). `prefix` is the
  // dotted name of the section in messages (default "tls").
  absl::Status Validate(const std::string& prefix = "tls") const;
};

// Reads `section` (keys insecure, ca, cert, key, client_cert, client_key, server_name) into
// *out, resolving relative paths against `config_file`'s directory. Type errors are reported
// by the document's Finish(); call Validate() after.
void ReadTlsConfig(YamlSection section, const std::string& config_file, TlsConfig* out);

// The PEM text of one identity: the CA bundle, a certificate chain and its key.
struct TlsMaterial {
  std::string ca_pem;
  std::string cert_pem;
  std::string key_pem;
};

// Reads and checks the CA, `cert_file` and `key_file` (the given pair, not necessarily those
// of `config`). Errors name the file and what is wrong with it: NotFound (missing),
// PermissionDenied (unreadable), InvalidArgument (empty, not a PEM certificate, not a PEM
// private key, or a key that does not belong to the certificate).
absl::StatusOr<TlsMaterial> LoadTlsMaterial(const std::string& ca_file,
                                            const std::string& cert_file,
                                            const std::string& key_file);

// Server credentials: plaintext when !config.enabled(); otherwise TLS presenting cert/key,
// requiring a client certificate verified against the CA (mutual TLS).
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const TlsConfig& config);

// Channel credentials: plaintext when !config.enabled(); otherwise TLS verifying the server
// against the CA and presenting `client_cert_file`/`client_key_file` when set (learner), else
// cert/key. When config.server_name is set it is put into *args as the target name override.
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const TlsConfig& config, grpc::ChannelArguments* args);

// A channel to `address` with MakeChannelCredentials and `args`.
absl::StatusOr<std::shared_ptr<grpc::Channel>> MakeChannel(const std::string& address,
                                                           const TlsConfig& config,
                                                           grpc::ChannelArguments args = {});

// Loads and checks every file `config` names (LoadTlsMaterial for cert/key and for
// client_cert/client_key when set); OK for a plaintext config. For --check-config.
absl::Status CheckTlsFiles(const TlsConfig& config);

// One line for start-up logs: "TLS (ca FILE, cert FILE)", "plaintext (tls.insecure)" or
// "plaintext (no tls section: set tls.ca/cert/key, or tls.insecure: true)".
std::string TlsSummary(const TlsConfig& config);

// The rpl identity of a certificate (see the top of this file).
struct PeerIdentity {
  std::string fleet;
  std::string role;  // "actor", "learner", "operator", ...
  std::string id;    // the actor id for actors
};

// Parses "spiffe://rpl/<fleet>/<role>/<id>"; InvalidArgument naming the URI otherwise. Each
// part is 1..64 bytes of letters, digits, '_', '.', '-'.
absl::StatusOr<PeerIdentity> ParseIdentityUri(const std::string& uri);
// The URI of `identity`.
std::string IdentityUri(const PeerIdentity& identity);

// The rpl identity of the first certificate in `cert_pem` (its first URI SAN that parses);
// NotFound when it has none, InvalidArgument when it is not a PEM certificate.
absl::StatusOr<PeerIdentity> CertificateIdentity(const std::string& cert_pem);

// The identity of the peer of a call, from its verified client certificate's URI SANs (the
// first that parses). PermissionDenied saying why when the call has no authenticated peer
// (plaintext) or the certificate carries no rpl identity.
absl::StatusOr<PeerIdentity> PeerIdentityOf(const grpc::AuthContext& auth);

}  // namespace rpl

#endif  // RPL_COMMON_TLS_H_
