#include "cli/commands.h"

#include <cstdio>
#include <iostream>

#include "absl/strings/str_cat.h"

namespace rpl::cli {

int ExitCodeOf(const absl::Status& s) {
  if (s.ok()) return 0;
  return absl::IsInvalidArgument(s) || absl::IsNotFound(s) || absl::IsFailedPrecondition(s) ? 2 : 1;
}

int Fail(const absl::Status& s, const char* program) {
  std::fprintf(stderr, "%s: %s\n", program, std::string(s.message()).c_str());
  return ExitCodeOf(s);
}

bool AnyTlsFlag(const TlsConfig& tls) {
  return !tls.ca_file.empty() || !tls.cert_file.empty() || !tls.key_file.empty();
}

absl::Status CheckTlsFlagsTogether(const TlsConfig& tls, absl::string_view why) {
  if (!AnyTlsFlag(tls)) return absl::OkStatus();
  const std::pair<const char*, const std::string*> parts[] = {
      {"--tls-ca", &tls.ca_file}, {"--tls-cert", &tls.cert_file}, {"--tls-key", &tls.key_file}};
  for (const auto& [flag, value] : parts) {
    if (value->empty()) return absl::InvalidArgumentError(absl::StrCat(flag, " is missing: ", why));
  }
  return absl::OkStatus();
}

void AddServeSecurityOptions(CLI::App* cmd, ServeSecurityFlags* f) {
  cmd->add_option("--tls-ca", f->tls.ca_file,
                  "Mutual TLS: the fleet CA certificate (PEM); clients must present a "
                  "certificate it signed (with --tls-cert, --tls-key, --fleet)");
  cmd->add_option("--tls-cert", f->tls.cert_file,
                  "Mutual TLS: the server certificate (PEM, e.g. server.crt of `rpl certs`)");
  cmd->add_option("--tls-key", f->tls.key_file, "Mutual TLS: its private key (PEM)");
  cmd->add_option("--fleet", f->fleet,
                  "With TLS: the fleet whose certificates may download (spiffe://rpl/<fleet>/...; "
                  "an actor certificate only for its own vehicles)");
  cmd->add_option("--signing-key", f->signing_key,
                  "Sign every published version with this Ed25519 private key "
                  "(policy_signing_key.pem of `rpl keygen`, mode 0600)");
}

// Checks the flags and loads what they name before anything is served or published: every TLS
// file (errors name the file), the signing key. InvalidArgument naming the flag otherwise.
// Returns the signing key, null without --signing-key.
absl::StatusOr<std::shared_ptr<const SigningKey>> LoadServeSecurity(const ServeSecurityFlags& f) {
  const TlsConfig& tls = f.tls;
  if (absl::Status s = CheckTlsFlagsTogether(
          tls, "mutual TLS needs --tls-ca, --tls-cert and --tls-key together");
      !s.ok()) {
    return s;
  }
  if (AnyTlsFlag(tls)) {
    if (f.fleet.empty()) {
      return absl::InvalidArgumentError(
          "--fleet is required with --tls-ca (the fleet whose vehicle certificates may "
          "download, as rpl-learner's fleet)");
    }
  } else if (!f.fleet.empty()) {
    return absl::InvalidArgumentError(
        "--fleet needs --tls-ca, --tls-cert and --tls-key (the fleet is read from the client "
        "certificates)");
  }
  if (!f.fleet.empty()) {
    if (!ParseIdentityUri(IdentityUri({f.fleet, "learner", "learner"})).ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--fleet '", f.fleet, "' has to be 1..64 bytes of letters, digits, _ . -"));
    }
  }
  if (absl::Status s = CheckTlsFiles(tls); !s.ok()) {
    // Missing, unreadable or garbage PEM files are bad input (exit 2), named in the message.
    return absl::InvalidArgumentError(absl::StrCat("TLS: ", s.message()));
  }
  if (f.signing_key.empty()) return std::shared_ptr<const SigningKey>();
  auto key = SigningKey::Load(f.signing_key);
  if (!key.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--signing-key: ", key.status().message()));
  }
  return std::make_shared<const SigningKey>(*std::move(key));
}

// "mutual TLS (fleet F, ca FILE, cert FILE)" or a plaintext warning (rpl-learner warns the
// same without a tls section); and the signing.
std::string ServeSecuritySummary(const ServeSecurityFlags& f, const SigningKey* key) {
  return absl::StrCat(
      f.tls.enabled()
          ? absl::StrCat("mutual TLS (fleet ", f.fleet, ", ca ", f.tls.ca_file, ", cert ",
                         f.tls.cert_file, ")")
          : "warning: gRPC plaintext (no --tls-ca/--tls-cert/--tls-key), as rpl-learner "
            "without a tls section",
      ", ",
      key != nullptr ? absl::StrCat("versions signed with key ", key->key_id())
                     : "versions unsigned (no --signing-key)");
}

absl::StatusOr<fleet_sim::SimConfig> LoadConfig(const std::string& path) {
  if (path.empty()) return fleet_sim::SimConfig();
  return fleet_sim::LoadSimConfig(path);
}

int PrintFigures(const absl::StatusOr<nlohmann::json>& r, bool as_json) {
  if (!r.ok()) return Fail(r.status());
  if (as_json) {
    std::cout << r->dump() << std::endl;
  } else {
    for (const auto& [k, v] : r->items()) std::printf("  %-32s %s\n", k.c_str(), v.dump().c_str());
  }
  return 0;
}

}  // namespace rpl::cli
