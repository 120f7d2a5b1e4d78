// rpl serve-policy, fetch-policy, keygen, policy rollback | list and certs: policies, keys and
// certificates.
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/string_view.h"
#include "actor/policy_client.h"
#include "cli/commands.h"
#include "common/atomic_file.h"
#include "common/dev_certs.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

using nlohmann::json;

// rpl keygen: a new policy signing key pair in `dir`.
int RunKeygen(const std::string& dir, bool force, bool as_json) {
  auto key = WriteNewKeyPair(dir, force);
  if (!key.ok()) return Fail(key.status());
  const std::string priv = (std::filesystem::path(dir) / kPrivateKeyFileName).string();
  const std::string pub = (std::filesystem::path(dir) / kPublicKeyFileName).string();
  if (as_json) {
    std::cout << json{{"key_id", key->key_id()}, {"private_key", priv}, {"public_key", pub}}.dump()
              << std::endl;
  } else {
    std::cout << "key " << key->key_id()
              << "\n  private (learner's signing_key_path, mode 0600): " << priv
              << "\n  public (actors' policy_public_keys): " << pub << std::endl;
  }
  return 0;
}

json PolicyJson(const learner::PublishedPolicy& p) {
  return json{{"version", p.version},
              {"create_time_unix_ms", p.create_time_unix_ms},
              {"agent", policy::AgentKindName(p.kind)},
              {"layer_sizes", p.layer_sizes},
              {"sha256", p.weights_sha256},
              {"residual_active", p.residual_active},
              {"rollback", p.rollback},
              {"rollback_to_version", p.rollback_to_version},
              {"signing_key_id", p.signing_key_id}};
}

absl::StatusOr<std::unique_ptr<learner::PolicyStore>> OpenStore(const std::string& dir,
                                                                const std::string& key_path) {
  if (!std::filesystem::is_directory(dir)) {
    return absl::NotFoundError("--store " + dir + ": not a directory");
  }
  learner::PolicyStoreOptions options{.directory = dir};
  if (!key_path.empty()) {
    auto key = SigningKey::Load(key_path);
    if (!key.ok()) return key.status();
    options.signing_key = std::make_shared<const SigningKey>(*std::move(key));
  }
  return learner::PolicyStore::Open(options);
}

// rpl policy rollback: a signed rollback version in a (stopped) learner's store.
int RunPolicyRollback(const std::string& store_dir, uint64_t to, const std::string& key_path,
                      bool as_json) {
  auto store = OpenStore(store_dir, key_path);
  if (!store.ok()) return Fail(store.status());
  auto p = (*store)->PublishRollback(to);
  if (!p.ok()) return Fail(p.status());
  if (as_json) {
    std::cout << PolicyJson(**p).dump() << std::endl;
  } else {
    std::cout << "published version " << (*p)->version << ": rollback to the weights of version "
              << (*p)->rollback_to_version << " (sha256 " << (*p)->weights_sha256
              << ", signed by key " << (*p)->signing_key_id << ")" << std::endl;
  }
  return 0;
}

// rpl policy list: the versions a store holds (verified with --key).
int RunPolicyList(const std::string& store_dir, const std::string& key_path, bool as_json) {
  auto store = OpenStore(store_dir, key_path);
  if (!store.ok()) return Fail(store.status());
  json all = json::array();
  for (const auto& p : (*store)->List()) {
    if (as_json) {
      all.push_back(PolicyJson(*p));
    } else {
      std::cout << "version " << p->version << " created_ms " << p->create_time_unix_ms << " "
                << policy::AgentKindName(p->kind) << " residual "
                << (p->residual_active ? "on" : "off") << " sha256 " << p->weights_sha256
                << (p->rollback ? " rollback_to " + std::to_string(p->rollback_to_version) : "")
                << (p->signing_key_id.empty() ? " unsigned" : " key " + p->signing_key_id)
                << std::endl;
    }
  }
  if (as_json) std::cout << all.dump() << std::endl;
  return (*store)->load_errors().empty() ? 0 : 1;
}
// Publishes a policy file and serves it until SIGINT or SIGTERM.
int RunServePolicy(const std::string& policy_path, const std::string& listen,
                   const std::string& store_dir, const ServeSecurityFlags& security, bool as_json) {
  // Block the stop signals in every thread (gRPC's inherit this mask) and wait for them here.
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);

  // A policy file, or a training output directory holding policy.rplw (as for rpl eval).
  const std::string path =
      std::filesystem::is_directory(policy_path) ? policy_path + "/policy.rplw" : policy_path;
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail(absl::NotFoundError("--policy " + path + ": cannot open"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  // The TLS files and the signing key are checked before anything is published (a store
  // directory gets no version from a command that then fails).
  auto signing_key = LoadServeSecurity(security);
  if (!signing_key.ok()) return Fail(signing_key.status());
  auto store = learner::PolicyStore::Open({.directory = store_dir, .signing_key = *signing_key});
  if (!store.ok()) return Fail(store.status());
  auto published = (*store)->PublishBytes(bytes.str(), path);
  if (!published.ok()) return Fail(published.status());
  auto server = learner::PolicyServer::Start(
      store->get(), {.listen_address = listen, .tls = security.tls, .fleet = security.fleet});
  if (!server.ok()) return Fail(server.status());
  const auto& p = **published;
  if (as_json) {
    json j = {{"address", (*server)->address()},
              {"version", p.version},
              {"agent", policy::AgentKindName(p.kind)},
              {"layer_sizes", p.layer_sizes},
              {"sha256", p.weights_sha256},
              {"tls", security.tls.enabled()},
              {"fleet", security.fleet},
              {"signing_key_id", p.signing_key_id}};
    std::cout << j.dump() << std::endl;
  } else {
    std::cout << "rpl serve-policy: listening on " << (*server)->address() << std::endl;
    std::fprintf(stderr, "rpl serve-policy: version %llu (%s, actor %s, sha256 %s) from %s\n",
                 static_cast<unsigned long long>(p.version), policy::AgentKindName(p.kind),
                 absl::StrJoin(p.layer_sizes, "x").c_str(), p.weights_sha256.c_str(), path.c_str());
  }
  std::fprintf(stderr, "rpl serve-policy: %s\n",
               ServeSecuritySummary(security, signing_key->get()).c_str());
  int sig = 0;
  sigwait(&stop, &sig);
  std::fprintf(stderr, "rpl serve-policy: %s, shutting down\n",
               sig == SIGINT ? "SIGINT" : "SIGTERM");
  (*server)->Shutdown();
  (*store)->Close();
  return 0;
}

// Downloads the latest (or a given) version and writes it as a policy file.
int RunFetchPolicy(const std::string& server, const std::string& vehicle, const std::string& out,
                   uint64_t version, double timeout_s, const TlsConfig& tls,
                   const std::vector<std::string>& public_keys, bool as_json) {
  const bool any_tls = AnyTlsFlag(tls);
  if (absl::Status s = CheckTlsFlagsTogether(
          tls,
          "over TLS the policy API requires a client certificate of the fleet CA "
          "(--tls-ca, --tls-cert and --tls-key together)");
      !s.ok()) {
    return Fail(s);
  }
  std::shared_ptr<actor::PolicyTrust> trust;
  if (!public_keys.empty()) {
    auto keys = TrustedKeys::Load(public_keys);
    if (!keys.ok()) {
      return Fail(
          absl::InvalidArgumentError(absl::StrCat("--public-key: ", keys.status().message())));
    }
    trust = std::make_shared<actor::PolicyTrust>();
    trust->keys = *std::move(keys);
    trust->require_signed = true;
  }
  auto client = actor::PolicyClient::Create({.server_address = server,
                                             .vehicle_id = vehicle,
                                             .rpc_timeout = absl::Seconds(timeout_s),
                                             .trust = trust,
                                             .tls = tls});
  if (!client.ok()) {
    if (absl::IsNotFound(client.status()) || absl::IsPermissionDenied(client.status())) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("TLS: ", client.status().message())));
    }
    return Fail(client.status());
  }
  auto got = version > 0 ? (*client)->Fetch(version) : (*client)->FetchLatest();
  if (!got.ok()) {
    if (absl::IsUnavailable(got.status()) && !any_tls) {
      // A TLS server refuses a plaintext client in the handshake: say what to try.
      return Fail(absl::Status(
          got.status().code(),
          absl::StrCat(got.status().message(),
                       " (if the server runs mutual TLS, give --tls-ca, --tls-cert and --tls-key "
                       "with a client certificate of its fleet)")));
    }
    return Fail(got.status());
  }
  if (absl::Status s = WriteFileAtomically(out, got->weights); !s.ok()) return Fail(s);
  if (as_json) {
    json j = {{"version", got->version},
              {"agent", policy::AgentKindName(got->policy.kind)},
              {"layer_sizes", got->policy.actor.layer_sizes()},
              {"residual_active", got->policy.residual_active},
              {"sha256", got->weights_sha256},
              {"bytes", got->weights.size()},
              {"signing_key_id", got->signing_key_id},
              {"signature_verified", got->signature_verified},
              {"out", out}};
    std::cout << j.dump() << "\n";
  } else {
    std::printf("fetched version %llu (%s, actor %s, sha256 %s) from %s -> %s\n",
                static_cast<unsigned long long>(got->version),
                policy::AgentKindName(got->policy.kind),
                absl::StrJoin(got->policy.actor.layer_sizes(), "x").c_str(),
                got->weights_sha256.c_str(), server.c_str(), out.c_str());
    if (got->signature_verified) {
      std::printf("  signature verified (key %s)\n", got->signing_key_id.c_str());
    } else if (!got->signing_key_id.empty()) {
      std::printf("  signed by key %s, not verified (no --public-key)\n",
                  got->signing_key_id.c_str());
    }
  }
  return 0;
}

// Every subcommand's --json here.
bool& AsJson() {
  static bool as_json = false;
  return as_json;
}

void AddServePolicy(CLI::App* app, Commands* commands) {
  bool& as_json = AsJson();
  // rpl serve-policy
  CLI::App* serve = app->add_subcommand(
      "serve-policy", "Publish a policy file (version 1) and serve it over gRPC until Ctrl-C");
  static std::string serve_policy, listen = "127.0.0.1:0", store_dir;
  serve->add_option("--policy", serve_policy, "Policy file (.rplw) or training directory")
      ->required();
  serve->add_option("--listen", listen, "host:port; port 0 picks one (printed)")
      ->capture_default_str();
  serve->add_option("--store-dir", store_dir,
                    "Persist versions here and continue their numbering (default: memory only)");
  static ServeSecurityFlags serve_security;
  AddServeSecurityOptions(serve, &serve_security);
  serve->add_flag("--json", as_json, "Print the bound address as JSON");
  commands->Add(serve, [] {
    return RunServePolicy(serve_policy, listen, store_dir, serve_security, AsJson());
  });
}

void AddFetchPolicy(CLI::App* app, Commands* commands) {
  bool& as_json = AsJson();
  // rpl fetch-policy
  CLI::App* fetch = app->add_subcommand("fetch-policy", "Download a policy version to a file");
  static std::string fetch_server, vehicle, fetch_out;
  static uint64_t fetch_version = 0;
  static double fetch_timeout_s = 5.0;
  fetch->add_option("--server", fetch_server, "Policy server host:port")->required();
  fetch->add_option("--vehicle", vehicle, "This vehicle's id")->required();
  fetch->add_option("--out", fetch_out, "Policy file to write (for rpl eval --policy)")->required();
  fetch->add_option("--version", fetch_version, "A given version (default: the latest)");
  fetch->add_option("--timeout", fetch_timeout_s, "Seconds per call")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  static TlsConfig fetch_tls;
  fetch->add_option("--tls-ca", fetch_tls.ca_file, "Over TLS: the fleet CA certificate (PEM)");
  fetch->add_option("--tls-cert", fetch_tls.cert_file,
                    "Over TLS: a client certificate of the fleet covering --vehicle (PEM)");
  fetch->add_option("--tls-key", fetch_tls.key_file, "Over TLS: its key (PEM)");
  static std::vector<std::string> fetch_public_keys;
  fetch->add_option("--public-key", fetch_public_keys,
                    "Require a signature that verifies under this public key "
                    "(policy_signing_key.pub.pem of `rpl keygen`; repeatable)");
  fetch->add_flag("--json", as_json, "Print JSON");
  commands->Add(fetch, [] {
    return RunFetchPolicy(fetch_server, vehicle, fetch_out, fetch_version, fetch_timeout_s,
                          fetch_tls, fetch_public_keys, AsJson());
  });
}

void AddKeygen(CLI::App* app, Commands* commands) {
  bool& as_json = AsJson();
  // rpl keygen
  CLI::App* keygen =
      app->add_subcommand("keygen", "Make an Ed25519 policy signing key pair (docs/security.md)");
  static std::string keygen_out;
  static bool keygen_force = false;
  keygen
      ->add_option("--out", keygen_out,
                   "Directory for policy_signing_key.pem (0600) and policy_signing_key.pub.pem")
      ->required();
  keygen->add_flag("--force", keygen_force, "Replace an existing key");
  keygen->add_flag("--json", as_json, "Print JSON");
  commands->Add(keygen, [] { return RunKeygen(keygen_out, keygen_force, AsJson()); });
}

void AddPolicyStoreCommands(CLI::App* app, Commands* commands) {
  bool& as_json = AsJson();
  // rpl policy rollback | list
  CLI::App* policy_cmd = app->add_subcommand("policy", "A learner's policy store");
  policy_cmd->require_subcommand(1);
  CLI::App* rollback = policy_cmd->add_subcommand(
      "rollback",
      "Publish a signed rollback to an earlier version's weights (stop the learner first)");
  static std::string policy_store_dir, policy_key;
  static uint64_t rollback_to = 0;
  rollback
      ->add_option("--store", policy_store_dir,
                   "The store directory (the learner's OUT_DIR/policy_versions)")
      ->required();
  rollback->add_option("--to", rollback_to, "The version whose weights the fleet goes back to")
      ->required()
      ->check(CLI::PositiveNumber);
  rollback->add_option("--key", policy_key, "The learner's signing key (policy_signing_key.pem)")
      ->required();
  rollback->add_flag("--json", as_json, "Print JSON");
  CLI::App* list = policy_cmd->add_subcommand("list", "List the versions of a store");
  list->add_option("--store", policy_store_dir, "The store directory")->required();
  list->add_option("--key", policy_key, "Verify every version's signature with this key");
  list->add_flag("--json", as_json, "Print JSON");
  commands->Add(rollback, [] {
    return RunPolicyRollback(policy_store_dir, rollback_to, policy_key, AsJson());
  });
  commands->Add(list, [] { return RunPolicyList(policy_store_dir, policy_key, AsJson()); });
}

void AddCerts(CLI::App* app, Commands* commands) {
  // rpl certs
  CLI::App* certs = app->add_subcommand(
      "certs",
      "Development mode: make a fleet CA and the server and client certificates of a "
      "fleet (OpenSSL; keys 0600)");
  static DevCertsOptions certs_options;
  static int certs_actors = 0;
  certs->add_option("--out", certs_options.out_dir, "Directory for the PEM files")->required();
  certs->add_option("--fleet", certs_options.fleet, "The fleet's name")->required();
  certs
      ->add_option("--actors", certs_actors,
                   "Actor client certificates for ids a0 ... a{N-1} (as `rpl fleet up` names "
                   "its actors)")
      ->check(CLI::NonNegativeNumber);
  certs
      ->add_option("--actor-ids", certs_options.actor_ids,
                   "Further actor ids to issue certificates for (comma-separated)")
      ->delimiter(',');
  certs
      ->add_option("--dns", certs_options.dns_names,
                   "Extra DNS names of the server certificate (comma-separated)")
      ->delimiter(',');
  certs
      ->add_option("--ip", certs_options.ip_addresses,
                   "Extra IP addresses of the server certificate (comma-separated)")
      ->delimiter(',');
  certs->add_option("--days", certs_options.validity_days, "Validity of every certificate")
      ->capture_default_str();
  certs->add_flag("--force", certs_options.overwrite, "Replace an existing CA in --out");
  commands->Add(certs, [] {
    std::vector<std::string> ids;
    for (int i = 0; i < certs_actors; ++i) ids.push_back("a" + std::to_string(i));
    ids.insert(ids.end(), certs_options.actor_ids.begin(), certs_options.actor_ids.end());
    certs_options.actor_ids = ids;
    if (absl::Status s = WriteDevCerts(certs_options); !s.ok()) return Fail(s, "rpl certs");
    std::printf(
        "rpl certs: fleet %s CA, server, learner, operator and %zu actor certificates "
        "in %s\n",
        certs_options.fleet.c_str(), ids.size(), certs_options.out_dir.c_str());
    return 0;
  });
}

}  // namespace

void AddPolicyCommands(CLI::App& app, Commands* commands) {
  AddServePolicy(&app, commands);
  AddFetchPolicy(&app, commands);
  AddKeygen(&app, commands);
  AddPolicyStoreCommands(&app, commands);
  AddCerts(&app, commands);
}

}  // namespace rpl::cli
