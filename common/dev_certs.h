// Development-mode certificates (`rpl certs`, `rpl fleet up`): a fleet CA and the server and
// client certificates of one fleet, made with the OpenSSL 3 C API (ECDSA P-256 keys, SHA-256
// signatures). For development and tests; production fleets supply their own PKI (see
// docs/security.md).
//
// Files written into the output directory (keys 0600, certificates 0644, each written to a
// temporary file and renamed into place):
//   ca.crt, ca.key                 the fleet CA (CN "rpl fleet CA <fleet>", O <fleet>)
//   server.crt, server.key         the replay's and the learner's server certificate: DNS SANs
//                                  localhost, rpl-replay, rpl-learner (the compose service
//                                  names) and the extra dns_names; IP SANs 127.0.0.1, ::1 and
//                                  ip_addresses; URI spiffe://rpl/<fleet>/server/server
//   learner.crt, learner.key       the learner's client certificate (to the replay service):
//                                  spiffe://rpl/<fleet>/learner/learner
//   operator.crt, operator.key     a fleet-wide client certificate for tools (`rpl health`):
//                                  spiffe://rpl/<fleet>/operator/operator
//   actor-<id>.crt, actor-<id>.key one per actor id: spiffe://rpl/<fleet>/actor/<id>
// Subject CN is the id, O the fleet (see common/tls.h for the identity's use).
#ifndef RPL_COMMON_DEV_CERTS_H_
#define RPL_COMMON_DEV_CERTS_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/tls.h"

namespace rpl {

struct DevCertsOptions {
  // Where the files go; created when missing. Required.
  std::string out_dir;
  // The fleet name (1..64 bytes of letters, digits, '_', '.', '-'). Required.
  std::string fleet;
  // The actor ids to issue client certificates for (each a valid identity part).
  std::vector<std::string> actor_ids;
  // Extra DNS names and IP addresses (IPv4 or IPv6 text) of the server certificate.
  std::vector<std::string> dns_names;
  std::vector<std::string> ip_addresses;
  // Validity of every certificate from an hour ago, days, >= 1. Default 365.
  int validity_days = 365;
  // false: FailedPrecondition when out_dir/ca.key exists already (an existing CA is not
  // replaced by accident). true: every file is rewritten.
  bool overwrite = false;

  // InvalidArgument naming the first bad field.
  absl::Status Validate() const;
};

// Writes the files above. Errors: a bad option, an existing CA without overwrite, a file that
// cannot be written (naming it).
absl::Status WriteDevCerts(const DevCertsOptions& options);

// Issues one more client certificate signed by the CA in `dir` (ca.crt, ca.key) as
// dir/<name>.crt and dir/<name>.key. `identity` with an empty role: a certificate without an
// rpl identity URI (CN = name). For tests and for adding an actor to a dev fleet.
absl::Status IssueClientCert(const std::string& dir, const std::string& name,
                             const PeerIdentity& identity, int validity_days = 365);

// The TlsConfig of a file pair in `dir` ("server", "learner", "actor-a0", ...): ca.crt plus
// <name>.crt / <name>.key, absolute paths.
TlsConfig DevTlsConfig(const std::string& dir, const std::string& name);

}  // namespace rpl

#endif  // RPL_COMMON_DEV_CERTS_H_
