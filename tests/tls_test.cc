// Transport security of the gRPC endpoints over real gRPC on 127.0.0.1:0, with certificates
// from the dev-mode generator (common/dev_certs.h): mutual TLS to the PolicyService and the
// ReplayService, refusals of plaintext clients, of certificates of another CA, of another
// fleet and of vehicles outside a certificate's identity (PERMISSION_DENIED, counted in the
// policy API's metrics), the errors for missing and garbage PEM files, `rpl certs` as a user
// runs it, and `rpl serve-policy` / `rpl train --serve` over mutual TLS with signed versions
// (`rpl fetch-policy` verifying them).
#include "common/tls.h"

#include <sys/stat.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "actor/policy_client.h"
#include "common/dev_certs.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "nlohmann/json.hpp"
#include "policy/mlp.h"
#include "policy/weights.h"
#include "prometheus/text_serializer.h"
#include "replay/replay_client.h"
#include "replay/replay_service.h"
#include "replay/table.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

learner::AgentPolicy SmallPolicy() {
  learner::AgentPolicy p;
  p.kind = policy::AgentKind::kRpl;
  p.actor = *policy::Mlp::Create(
      {policy::ObservationSize(p.kind, policy::ObservationMode::kEcoAssist), 8, policy::kHeadSize},
      {.seed = 1});
  return p;
}

std::string ReadAll(const fs::path& p) {
  std::ifstream f(p);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

class TlsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) / absl::StrCat("tls_", info->name(), "_", getpid());
    fs::remove_all(dir_);
    DevCertsOptions o;
    o.out_dir = (dir_ / "alpha").string();
    o.fleet = "alpha";
    o.actor_ids = {"a0", "a1"};
    ASSERT_TRUE(WriteDevCerts(o).ok());
    // Same fleet name, another CA.
    o.out_dir = (dir_ / "rogue").string();
    ASSERT_TRUE(WriteDevCerts(o).ok());
    // Fleet A's CA, fleet B's identity; and a certificate without an rpl identity.
    ASSERT_TRUE(IssueClientCert(alpha(), "beta-a0", {"beta", "actor", "a0"}).ok());
    ASSERT_TRUE(IssueClientCert(alpha(), "anonymous", {"", "", "anonymous"}).ok());

    store_ = *learner::PolicyStore::Open({});
    ASSERT_TRUE(store_->Publish(SmallPolicy()).ok());
    auto server = learner::PolicyServer::Start(
        store_.get(), {.listen_address = "127.0.0.1:0",
                       .metrics_registry = &registry_,
                       .tls = DevTlsConfig(alpha(), "server"),
                       .fleet = "alpha"});
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
  }
  void TearDown() override {
    server_.reset();
    if (!HasFailure()) fs::remove_all(dir_);
  }

  std::string alpha() const { return (dir_ / "alpha").string(); }

  absl::StatusOr<actor::FetchedPolicy> Fetch(const TlsConfig& tls, const std::string& vehicle) {
    auto client = actor::PolicyClient::Create({.server_address = server_->address(),
                                               .vehicle_id = vehicle,
                                               .rpc_timeout = absl::Seconds(20),
                                               .tls = tls});
    if (!client.ok()) return client.status();
    return (*client)->FetchLatest();
  }

  double Requests(const std::string& method, const std::string& code) {
    auto samples = ParseMetrics(prometheus::TextSerializer().Serialize(registry_.Collect()));
    return FindMetric(samples, "rpl_policy_api_requests_total",
                      {{"method", method}, {"code", code}})
        .value_or(0);
  }

  fs::path dir_;
  prometheus::Registry registry_;
  std::unique_ptr<learner::PolicyStore> store_;
  std::unique_ptr<learner::PolicyServer> server_;
};

TEST_F(TlsTest, PolicyServiceRoundTripOverMutualTls) {
  auto got = Fetch(DevTlsConfig(alpha(), "actor-a0"), "a0");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->version, 1u);
  // A vehicle of the actor ("<actor_id>-v<i>") and the fleet-wide roles.
  EXPECT_TRUE(Fetch(DevTlsConfig(alpha(), "actor-a0"), "a0-v3").ok());
  EXPECT_TRUE(Fetch(DevTlsConfig(alpha(), "learner"), "anything").ok());
  EXPECT_TRUE(Fetch(DevTlsConfig(alpha(), "operator"), "a1-v0").ok());
  EXPECT_EQ(Requests("GetLatestPolicy", "OK"), 4);
}

TEST_F(TlsTest, WatchAndCheckForUpdateOverMutualTls) {
  auto client = *actor::PolicyClient::Create({.server_address = server_->address(),
                                              .vehicle_id = "a1",
                                              .tls = DevTlsConfig(alpha(), "actor-a1")});
  auto update = client->CheckForUpdate(0);
  ASSERT_TRUE(update.ok()) << update.status();
  EXPECT_EQ(*update, 1u);
  uint64_t seen = 0;
  absl::Status s = client->Watch(0, [&](absl::StatusOr<actor::FetchedPolicy> p) {
    EXPECT_TRUE(p.ok()) << p.status();
    if (p.ok()) seen = p->version;
    return false;
  });
  EXPECT_TRUE(s.ok()) << s;
  EXPECT_EQ(seen, 1u);
}

TEST_F(TlsTest, PlaintextClientAgainstTlsServerFails) {
  TlsConfig plaintext;
  plaintext.insecure = true;
  auto got = Fetch(plaintext, "a0");
  ASSERT_FALSE(got.ok());
  EXPECT_TRUE(absl::IsUnavailable(got.status())) << got.status();
}

TEST_F(TlsTest, ClientWithoutCertificateIsRefused) {
  // Verifies the server but presents nothing: the handshake fails.
  TlsConfig tls = DevTlsConfig(alpha(), "actor-a0");
  auto ca = ReadAll(tls.ca_file);
  grpc::SslCredentialsOptions opts;
  opts.pem_root_certs = ca;
  auto channel = grpc::CreateChannel(server_->address(), grpc::SslCredentials(opts));
  actor::PolicyClient client(channel, {.server_address = server_->address(), .vehicle_id = "a0"});
  auto got = client.FetchLatest();
  ASSERT_FALSE(got.ok());
  EXPECT_TRUE(absl::IsUnavailable(got.status())) << got.status();
}

TEST_F(TlsTest, ClientCertificateOfAnotherCaIsRefused) {
  // The rogue client trusts alpha's server (so that only the client side can fail) but
  // presents a certificate of the rogue CA.
  TlsConfig tls = DevTlsConfig((dir_ / "rogue").string(), "actor-a0");
  tls.ca_file = DevTlsConfig(alpha(), "server").ca_file;
  auto got = Fetch(tls, "a0");
  ASSERT_FALSE(got.ok());
  EXPECT_TRUE(absl::IsUnavailable(got.status())) << got.status();
  EXPECT_EQ(Requests("GetLatestPolicy", "OK"), 0);
}

TEST_F(TlsTest, ServerCertificateOfAnotherCaIsRefusedByTheClient) {
  TlsConfig tls = DevTlsConfig(alpha(), "actor-a0");
  tls.ca_file = DevTlsConfig((dir_ / "rogue").string(), "server").ca_file;
  auto got = Fetch(tls, "a0");
  ASSERT_FALSE(got.ok());
  EXPECT_TRUE(absl::IsUnavailable(got.status())) << got.status();
}

TEST_F(TlsTest, CertificateOfAnotherFleetIsPermissionDenied) {
  auto got = Fetch(DevTlsConfig(alpha(), "beta-a0"), "a0");
  ASSERT_TRUE(absl::IsPermissionDenied(got.status())) << got.status();
  EXPECT_THAT(got.status().message(), HasSubstr("fleet 'beta'"));
  EXPECT_THAT(got.status().message(), HasSubstr("serves fleet 'alpha'"));
  EXPECT_EQ(Requests("GetLatestPolicy", "PERMISSION_DENIED"), 1);
}

TEST_F(TlsTest, CertificateWithoutIdentityIsPermissionDenied) {
  auto got = Fetch(DevTlsConfig(alpha(), "anonymous"), "a0");
  ASSERT_TRUE(absl::IsPermissionDenied(got.status())) << got.status();
  EXPECT_THAT(got.status().message(), HasSubstr("carries no rpl identity"));
}

TEST_F(TlsTest, VehicleOutsideTheCertificatesIdentityIsPermissionDenied) {
  const TlsConfig a0 = DevTlsConfig(alpha(), "actor-a0");
  for (const std::string vehicle : {"a1", "a1-v0", "a00", "a0x-v1", "v0-a0"}) {
    auto got = Fetch(a0, vehicle);
    ASSERT_TRUE(absl::IsPermissionDenied(got.status())) << vehicle << ": " << got.status();
    EXPECT_THAT(got.status().message(), HasSubstr("is not covered by the client certificate"));
  }
  // Every method with a vehicle id is scoped, the stream too.
  auto client = *actor::PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "a1-v0", .tls = a0});
  EXPECT_TRUE(absl::IsPermissionDenied(client->CheckForUpdate(0).status()));
  EXPECT_TRUE(absl::IsPermissionDenied(client->Fetch(1).status()));
  absl::Status watch = client->Watch(0, [](auto) { return false; });
  EXPECT_TRUE(absl::IsPermissionDenied(watch)) << watch;
  EXPECT_EQ(Requests("GetLatestPolicy", "PERMISSION_DENIED"), 5);
  EXPECT_EQ(Requests("CheckForUpdate", "PERMISSION_DENIED"), 1);
  EXPECT_EQ(Requests("GetPolicy", "PERMISSION_DENIED"), 1);
  // A stream is counted in its OnDone, which may run just after the client saw the status.
  for (int i = 0; i < 200 && Requests("WatchPolicies", "PERMISSION_DENIED") < 1; ++i) {
    absl::SleepFor(absl::Milliseconds(10));
  }
  EXPECT_EQ(Requests("WatchPolicies", "PERMISSION_DENIED"), 1);
}

TEST_F(TlsTest, ReplayServiceRoundTripOverMutualTls) {
  replay::TableOptions topt;
  topt.max_size = 100;
  topt.spec = {4, 3};
  auto table = replay::Table::Create(topt);
  ASSERT_TRUE(table.ok()) << table.status();
  auto server = replay::ReplayServer::Start(
      table->get(), nullptr,
      {.listen_address = "127.0.0.1:0", .tls = DevTlsConfig(alpha(), "server")});
  ASSERT_TRUE(server.ok()) << server.status();

  TlsConfig learner = DevTlsConfig(alpha(), "server");  // as learner.yaml: the server pair
  learner.client_cert_file = DevTlsConfig(alpha(), "learner").cert_file;
  learner.client_key_file = DevTlsConfig(alpha(), "learner").key_file;
  auto client = replay::ReplayClient::Create(
      {.server_address = (*server)->address(), .tls = learner});
  ASSERT_TRUE(client.ok()) << client.status();
  auto info = (*client)->GetInfo();
  ASSERT_TRUE(info.ok()) << info.status();

  TlsConfig plaintext;
  plaintext.insecure = true;
  auto plain = replay::ReplayClient::Create(
      {.server_address = (*server)->address(), .rpc_timeout = absl::Seconds(3),
       .tls = plaintext});
  ASSERT_TRUE(plain.ok());
  EXPECT_TRUE(absl::IsUnavailable((*plain)->GetInfo().status()));

  TlsConfig rogue = DevTlsConfig((dir_ / "rogue").string(), "learner");
  rogue.ca_file = learner.ca_file;
  auto other = replay::ReplayClient::Create(
      {.server_address = (*server)->address(), .rpc_timeout = absl::Seconds(3), .tls = rogue});
  ASSERT_TRUE(other.ok());
  EXPECT_TRUE(absl::IsUnavailable((*other)->GetInfo().status()));
}

TEST_F(TlsTest, MissingAndGarbagePemFilesNameTheFile) {
  const TlsConfig good = DevTlsConfig(alpha(), "actor-a0");
  const std::string missing = (dir_ / "nope.crt").string();
  auto m = LoadTlsMaterial(good.ca_file, missing, good.key_file);
  ASSERT_TRUE(absl::IsNotFound(m.status())) << m.status();
  EXPECT_THAT(m.status().message(), HasSubstr(missing));
  EXPECT_THAT(m.status().message(), HasSubstr("no such file"));

  const fs::path garbage = dir_ / "garbage.pem";
  std::ofstream(garbage) << "this is not PEM\n";
  m = LoadTlsMaterial(garbage.string(), good.cert_file, good.key_file);
  ASSERT_TRUE(absl::IsInvalidArgument(m.status())) << m.status();
  EXPECT_THAT(m.status().message(), HasSubstr(garbage.string()));
  EXPECT_THAT(m.status().message(), HasSubstr("not a PEM certificate"));

  m = LoadTlsMaterial(good.ca_file, good.cert_file, garbage.string());
  ASSERT_TRUE(absl::IsInvalidArgument(m.status())) << m.status();
  EXPECT_THAT(m.status().message(), HasSubstr("not a PEM private key"));

  const fs::path empty = dir_ / "empty.pem";
  std::ofstream(empty).flush();
  m = LoadTlsMaterial(empty.string(), good.cert_file, good.key_file);
  EXPECT_THAT(m.status().message(), HasSubstr("is empty"));

  // A key of another certificate.
  m = LoadTlsMaterial(good.ca_file, good.cert_file, DevTlsConfig(alpha(), "actor-a1").key_file);
  ASSERT_TRUE(absl::IsInvalidArgument(m.status())) << m.status();
  EXPECT_THAT(m.status().message(), HasSubstr("does not belong to the certificate"));

  // The servers and clients report the same errors.
  TlsConfig bad = DevTlsConfig(alpha(), "server");
  bad.cert_file = missing;
  auto server = learner::PolicyServer::Start(
      store_.get(), {.listen_address = "127.0.0.1:0", .tls = bad, .fleet = "alpha"});
  ASSERT_FALSE(server.ok());
  EXPECT_THAT(server.status().message(), HasSubstr(missing));
  auto client = actor::PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "a0", .tls = bad});
  ASSERT_FALSE(client.ok());
  EXPECT_THAT(client.status().message(), HasSubstr(missing));
  // TLS without a fleet at the policy server.
  server = learner::PolicyServer::Start(
      store_.get(), {.listen_address = "127.0.0.1:0", .tls = DevTlsConfig(alpha(), "server")});
  EXPECT_TRUE(absl::IsInvalidArgument(server.status())) << server.status();
}

TEST_F(TlsTest, ActorConfigWithRelativePathsAndAMismatchedCertificate) {
  // Paths relative to the config file's directory, wherever the process runs.
  auto check = [&](const std::string& actor_id, const std::string& pair) {
    const fs::path config = dir_ / "actor.yaml";
    std::ofstream(config, std::ios::trunc)
        << "actor_id: " << actor_id << "\npolicy_address: 127.0.0.1:1\ntls:\n  ca: alpha/ca.crt\n"
        << "  cert: alpha/" << pair << ".crt\n  key: alpha/" << pair << ".key\n";
    const fs::path out = dir_ / "check.out";
    const int rc = std::system(absl::StrCat("cd / && ", RPL_ACTOR, " --config ", config.string(),
                                            " --check-config >", out.string(), " 2>&1")
                                   .c_str());
    return std::make_pair(WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, ReadAll(out));
  };
  auto [ok_rc, ok_out] = check("a0", "actor-a0");
  EXPECT_EQ(ok_rc, 0) << ok_out;
  EXPECT_THAT(ok_out, HasSubstr("gRPC TLS (ca " + alpha()));
  auto [bad_rc, bad_out] = check("a0", "actor-a1");
  EXPECT_EQ(bad_rc, 2) << bad_out;
  EXPECT_THAT(bad_out, HasSubstr("is the certificate of actor 'a1'"));
  auto [missing_rc, missing_out] = check("a0", "actor-a7");
  EXPECT_EQ(missing_rc, 2) << missing_out;
  EXPECT_THAT(missing_out, HasSubstr(alpha() + "/actor-a7.crt: no such file"));
}

TEST(TlsConfigTest, YamlSectionResolvesPathsAgainstTheConfigFile) {
  auto doc = YamlDocument::LoadString(
      "tls:\n  ca: certs/ca.crt\n  cert: /abs/server.crt\n  key: server.key\n", "/etc/rpl/x.yaml");
  ASSERT_TRUE(doc.ok());
  TlsConfig c;
  ReadTlsConfig(doc->root().Section("tls"), "/etc/rpl/x.yaml", &c);
  ASSERT_TRUE(doc->Finish().ok());
  EXPECT_EQ(c.ca_file, "/etc/rpl/certs/ca.crt");
  EXPECT_EQ(c.cert_file, "/abs/server.crt");
  EXPECT_EQ(c.key_file, "/etc/rpl/server.key");
  EXPECT_TRUE(c.enabled());
  EXPECT_TRUE(c.Validate().ok());

  TlsConfig both = c;
  both.insecure = true;
  EXPECT_THAT(both.Validate().message(), HasSubstr("tls.ca"));
  TlsConfig no_key = c;
  no_key.key_file.clear();
  EXPECT_THAT(no_key.Validate().message(), HasSubstr("tls.key is required"));
  EXPECT_TRUE(TlsConfig{}.Validate().ok());
  EXPECT_TRUE(TlsConfig{}.unset());
}

TEST(TlsIdentityTest, ParsesOnlyWellFormedUris) {
  auto id = ParseIdentityUri("spiffe://rpl/fleet-a/actor/truck.7");
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ(id->fleet, "fleet-a");
  EXPECT_EQ(id->role, "actor");
  EXPECT_EQ(id->id, "truck.7");
  EXPECT_EQ(IdentityUri(*id), "spiffe://rpl/fleet-a/actor/truck.7");
  for (const char* bad : {"spiffe://other/a/actor/x", "spiffe://rpl/a/actor", "spiffe://rpl//actor/x",
                          "spiffe://rpl/a/actor/x/y", "spiffe://rpl/a b/actor/x"}) {
    EXPECT_FALSE(ParseIdentityUri(bad).ok()) << bad;
  }
}

TEST(RplCertsTest, WritesUsableFilesWithPrivateKeys) {
  const fs::path dir = fs::path(::testing::TempDir()) / absl::StrCat("rpl_certs_", getpid());
  fs::remove_all(dir);
  const std::string cmd = absl::StrCat(RPL_CLI, " certs --out ", dir.string(),
                                       " --fleet depot-7 --actors 2 --dns learner.example",
                                       " --ip 10.1.2.3 2>&1");
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  for (const std::string name :
       {"ca", "server", "learner", "operator", "actor-a0", "actor-a1"}) {
    struct stat st;
    ASSERT_EQ(stat((dir / (name + ".key")).c_str(), &st), 0) << name;
    EXPECT_EQ(st.st_mode & 0777, 0600u) << name;
    ASSERT_EQ(stat((dir / (name + ".crt")).c_str(), &st), 0) << name;
    EXPECT_EQ(st.st_mode & 0777, 0644u) << name;
    if (name != "ca") {
      auto m = LoadTlsMaterial((dir / "ca.crt").string(), (dir / (name + ".crt")).string(),
                               (dir / (name + ".key")).string());
      EXPECT_TRUE(m.ok()) << name << ": " << m.status();
    }
  }
  EXPECT_FALSE(fs::exists(dir / "actor-a2.crt"));
  // The CA is not replaced without --force.
  const std::string ca = ReadAll(dir / "ca.crt");
  EXPECT_NE(std::system(cmd.c_str()), 0);
  EXPECT_EQ(ReadAll(dir / "ca.crt"), ca);
  ASSERT_EQ(std::system((cmd.substr(0, cmd.size() - 5) + " --force 2>&1").c_str()), 0);
  EXPECT_NE(ReadAll(dir / "ca.crt"), ca);

  // The files serve: a policy server of fleet depot-7 on the extra IP's fallback 127.0.0.1.
  auto store = *learner::PolicyStore::Open({});
  ASSERT_TRUE(store->Publish(SmallPolicy()).ok());
  auto server = learner::PolicyServer::Start(
      store.get(), {.listen_address = "127.0.0.1:0",
                    .tls = DevTlsConfig(dir.string(), "server"),
                    .fleet = "depot-7"});
  ASSERT_TRUE(server.ok()) << server.status();
  auto client = actor::PolicyClient::Create({.server_address = (*server)->address(),
                                             .vehicle_id = "a1-v0",
                                             .tls = DevTlsConfig(dir.string(), "actor-a1")});
  ASSERT_TRUE(client.ok());
  auto got = (*client)->FetchLatest();
  EXPECT_TRUE(got.ok()) << got.status();
  // The names in the server certificate ("localhost" and --dns) verify when the client names
  // them (as the target name; the address stays 127.0.0.1 so the test does not depend on how
  // this machine resolves names), and a name outside it does not.
  for (const char* name : {"localhost", "learner.example", "other.example"}) {
    TlsConfig tls = DevTlsConfig(dir.string(), "actor-a0");
    tls.server_name = name;
    auto by_name = actor::PolicyClient::Create(
        {.server_address = (*server)->address(), .vehicle_id = "a0", .tls = tls});
    ASSERT_TRUE(by_name.ok()) << by_name.status();
    auto update = (*by_name)->CheckForUpdate(0);
    EXPECT_EQ(update.ok(), std::string(name) != "other.example") << name << ": " << update.status();
  }
  // `rpl fetch-policy` over TLS: its own vehicle, and one outside the certificate.
  const TlsConfig a1 = DevTlsConfig(dir.string(), "actor-a1");
  auto fetch = [&](const std::string& vehicle) {
    return std::system(absl::StrCat(RPL_CLI, " fetch-policy --server ", (*server)->address(),
                                    " --vehicle ", vehicle, " --out ",
                                    (dir / "fetched.rplw").string(), " --tls-ca ", a1.ca_file,
                                    " --tls-cert ", a1.cert_file, " --tls-key ", a1.key_file,
                                    " >/dev/null 2>&1")
                           .c_str());
  };
  EXPECT_EQ(fetch("a1-v2"), 0);
  EXPECT_TRUE(fs::exists(dir / "fetched.rplw"));
  EXPECT_NE(fetch("a0-v2"), 0);
  fs::remove_all(dir);

  // Bad arguments exit 2 with a message.
  EXPECT_NE(std::system(absl::StrCat(RPL_CLI, " certs --out ", dir.string(),
                                     " --fleet 'bad fleet' 2>/dev/null")
                            .c_str()),
            0);
}

// `rpl ARGS` through the shell: exit code and stdout + stderr.
struct CliResult {
  int code = -1;
  std::string out;
};
CliResult RunRpl(const std::string& args) {
  FILE* p = popen(absl::StrCat(RPL_CLI, " ", args, " 2>&1").c_str(), "r");
  CliResult r;
  if (p == nullptr) return r;
  std::array<char, 4096> buf;
  for (size_t n; (n = fread(buf.data(), 1, buf.size(), p)) > 0;) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// The TLS flags of a file pair in a `rpl certs` directory.
std::string TlsFlags(const std::string& dir, const std::string& name) {
  const TlsConfig c = DevTlsConfig(dir, name);
  return absl::StrCat(" --tls-ca ", c.ca_file, " --tls-cert ", c.cert_file, " --tls-key ",
                      c.key_file);
}

// `rpl certs` for fleets alpha (CA, server, actor a0) and beta (its own CA), a certificate of
// alpha's CA with a beta identity, `rpl keygen` twice, and a policy file.
class ServePolicyTlsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) / absl::StrCat("serve_tls_", info->name(), "_", getpid());
    fs::remove_all(dir_);
    for (const char* fleet : {"alpha", "beta"}) {
      const CliResult c = RunRpl(
          absl::StrCat("certs --out ", (dir_ / fleet).string(), " --fleet ", fleet, " --actors 1"));
      ASSERT_EQ(c.code, 0) << c.out;
    }
    ASSERT_TRUE(IssueClientCert(alpha(), "beta-a0", {"beta", "actor", "a0"}).ok());
    for (const char* keys : {"keys", "other_keys"}) {
      const CliResult k = RunRpl(absl::StrCat("keygen --json --out ", (dir_ / keys).string()));
      ASSERT_EQ(k.code, 0) << k.out;
      if (std::string(keys) == "keys") key_id_ = nlohmann::json::parse(k.out)["key_id"];
    }
    // A policy file, as a store writes one.
    auto store = learner::PolicyStore::Open({.directory = (dir_ / "src").string()});
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->Publish(SmallPolicy()).ok());
    (*store)->Close();
    for (const auto& e : fs::directory_iterator(dir_ / "src")) {
      if (e.path().extension() == ".rplw") policy_ = e.path().string();
    }
    ASSERT_FALSE(policy_.empty());
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  std::string alpha() const { return (dir_ / "alpha").string(); }
  std::string beta() const { return (dir_ / "beta").string(); }
  std::string private_key() const { return (dir_ / "keys" / kPrivateKeyFileName).string(); }
  std::string public_key(const char* keys = "keys") const {
    return (dir_ / keys / kPublicKeyFileName).string();
  }
  // serve-policy's flags over mutual TLS for fleet alpha, signing with keys/.
  std::string SecureFlags() const {
    return absl::StrCat(TlsFlags(alpha(), "server"), " --fleet alpha --signing-key ",
                        private_key());
  }
  std::string Fetch(const std::string& address, const std::string& vehicle) const {
    // Seconds per call: generous, as a TLS handshake on a loaded machine can take seconds.
    return absl::StrCat("fetch-policy --timeout 10 --server ", address, " --vehicle ", vehicle,
                        " --out ", (dir_ / "fetched.rplw").string());
  }

  fs::path dir_;
  std::string key_id_;
  std::string policy_;
};

TEST_F(ServePolicyTlsTest, ServesSignedVersionsOverMutualTlsToItsFleetOnly) {
  testing_process::Child server;
  std::vector<std::string> args = {RPL_CLI,    "serve-policy",  "--policy",   policy_,
                                   "--listen", "127.0.0.1:0",   "--json",     "--fleet",
                                   "alpha",    "--signing-key", private_key()};
  const TlsConfig server_tls = DevTlsConfig(alpha(), "server");
  for (const auto& [flag, file] :
       {std::pair<std::string, std::string>{"--tls-ca", server_tls.ca_file},
        {"--tls-cert", server_tls.cert_file},
        {"--tls-key", server_tls.key_file}}) {
    args.push_back(flag);
    args.push_back(file);
  }
  ASSERT_TRUE(server.Spawn(args, (dir_ / "serve.err").string()));
  const std::string line = server.WaitForPrefix("{", absl::Seconds(30));
  ASSERT_FALSE(line.empty()) << testing_process::ReadFile((dir_ / "serve.err").string());
  const auto started = nlohmann::json::parse(line);
  const std::string address = started["address"];
  EXPECT_EQ(started["tls"], true);
  EXPECT_EQ(started["fleet"], "alpha");
  EXPECT_EQ(started["signing_key_id"], key_id_);

  // Actor a0's certificate, for one of its vehicles: the version, its signature verified
  // under the public key of `rpl keygen`.
  CliResult r = RunRpl(Fetch(address, "a0-v0") + TlsFlags(alpha(), "actor-a0") +
                       " --json --public-key " + public_key());
  ASSERT_EQ(r.code, 0) << r.out;
  const auto got = nlohmann::json::parse(r.out);
  EXPECT_EQ(got["version"], 1);
  EXPECT_EQ(got["sha256"], started["sha256"]);
  EXPECT_EQ(got["signing_key_id"], key_id_);
  EXPECT_EQ(got["signature_verified"], true);
  EXPECT_TRUE(fs::exists(dir_ / "fetched.rplw"));
  // Another key's public half does not verify it.
  r = RunRpl(Fetch(address, "a0-v0") + TlsFlags(alpha(), "actor-a0") + " --public-key " +
             public_key("other_keys"));
  EXPECT_NE(r.code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr(key_id_));

  // No client certificate: plaintext is refused in the handshake, with a hint; half the TLS
  // flags are a usage error.
  r = RunRpl(Fetch(address, "a0-v0"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("give --tls-ca, --tls-cert and --tls-key"));
  r = RunRpl(Fetch(address, "a0-v0") + " --tls-ca " + server_tls.ca_file);
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_THAT(r.out, HasSubstr("--tls-cert is missing"));
  // Another fleet's identity (signed by this CA): refused by the fleet scoping, naming both.
  r = RunRpl(Fetch(address, "a0-v0") + TlsFlags(alpha(), "beta-a0"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("fleet 'beta'"));
  EXPECT_THAT(r.out, HasSubstr("serves fleet 'alpha'"));
  // Another fleet's CA: its certificate does not pass the handshake.
  TlsConfig other = DevTlsConfig(beta(), "actor-a0");
  r = RunRpl(absl::StrCat(Fetch(address, "a0-v0"), " --tls-ca ", server_tls.ca_file, " --tls-cert ",
                          other.cert_file, " --tls-key ", other.key_file));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("GetLatestPolicy"));
  // Its own certificate, another actor's vehicle.
  r = RunRpl(Fetch(address, "a1-v0") + TlsFlags(alpha(), "actor-a0"));
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("is not covered by the client certificate"));
  // The health probe of the deployments, with the operator certificate.
  r = RunRpl("health --timeout 10 --grpc " + address + TlsFlags(alpha(), "operator"));
  EXPECT_EQ(r.code, 0) << r.out;

  server.Signal(SIGTERM);
  EXPECT_EQ(server.Wait(absl::Seconds(20)), 0);
}

TEST_F(ServePolicyTlsTest, BadFlagsAndPemFilesAreErrorsNamingThem) {
  const std::string serve =
      absl::StrCat("serve-policy --policy ", policy_, " --listen 127.0.0.1:0 --store-dir ",
                   (dir_ / "store").string());
  fs::create_directories(dir_ / "store");
  const TlsConfig tls = DevTlsConfig(alpha(), "server");
  const std::string missing = (dir_ / "nope.crt").string();
  const fs::path garbage = dir_ / "garbage.pem";
  std::ofstream(garbage) << "this is not PEM\n";
  fs::permissions(garbage, fs::perms::owner_read | fs::perms::owner_write);
  struct Case {
    std::string flags;
    std::vector<std::string> says;
  };
  const std::vector<Case> cases = {
      {absl::StrCat(" --tls-ca ", tls.ca_file, " --tls-cert ", missing, " --tls-key ", tls.key_file,
                    " --fleet alpha"),
       {missing, "no such file"}},
      {absl::StrCat(" --tls-ca ", tls.ca_file, " --tls-cert ", tls.cert_file, " --tls-key ",
                    garbage.string(), " --fleet alpha"),
       {garbage.string(), "not a PEM private key"}},
      {absl::StrCat(" --tls-ca ", garbage.string(), " --tls-cert ", tls.cert_file, " --tls-key ",
                    tls.key_file, " --fleet alpha"),
       {garbage.string(), "not a PEM certificate"}},
      {TlsFlags(alpha(), "server"), {"--fleet is required with --tls-ca"}},
      {" --tls-ca " + tls.ca_file + " --fleet alpha", {"--tls-cert is missing"}},
      {" --fleet alpha", {"--fleet needs --tls-ca"}},
      {TlsFlags(alpha(), "server") + " --fleet 'a b'", {"--fleet 'a b'"}},
      {" --signing-key " + garbage.string(), {"--signing-key", garbage.string()}},
      {" --signing-key " + missing, {"--signing-key", missing}},
      // A public key is no signing key.
      {" --signing-key " + public_key(), {"--signing-key", public_key()}},
  };
  for (const Case& c : cases) {
    const CliResult r = RunRpl(serve + c.flags);
    EXPECT_EQ(r.code, 2) << c.flags << "\n" << r.out;
    for (const std::string& s : c.says) EXPECT_THAT(r.out, HasSubstr(s)) << c.flags;
  }
  // Nothing was published into the store by a command that failed.
  EXPECT_TRUE(fs::is_empty(dir_ / "store"));
  // The same checks guard `rpl train --serve`.
  const CliResult t =
      RunRpl(absl::StrCat("train --cycles 1 --publish-every 1 --out ", (dir_ / "run").string(),
                          " --serve 127.0.0.1:0", cases[0].flags));
  EXPECT_EQ(t.code, 2) << t.out;
  EXPECT_THAT(t.out, HasSubstr(missing));
  const CliResult no_serve = RunRpl(absl::StrCat("train --cycles 1 --out ", (dir_ / "run").string(),
                                                 TlsFlags(alpha(), "server"), " --fleet alpha"));
  EXPECT_EQ(no_serve.code, 2) << no_serve.out;
  EXPECT_THAT(no_serve.out, HasSubstr("give --serve"));
  EXPECT_FALSE(fs::exists(dir_ / "run" / "policy_versions"));
}

TEST_F(ServePolicyTlsTest, TrainServeServesSignedVersionsOverMutualTls) {
  // A training config small enough for a test (as tests/cli_test.cc's).
  const fs::path config = dir_ / "tiny.yaml";
  std::ofstream(config)
      << "agent: rpl\ntrain_cycle: artemis_urban\neval_cycle: artemis_urban\ncycles: 30\n"
         "learn_every_steps: 250\nbatch_transitions: 60\nmin_replay_sequences: 10\n"
         "checkpoint_every: 1\nfinal_eval_runs: 1\nfinal_eval_cycles: [artemis_urban]\n"
         "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 5\nmpo:\n  hidden_sizes: [16]\n "
         " num_samples: 4\n";
  const TlsConfig server_tls = DevTlsConfig(alpha(), "server");
  testing_process::Child train;
  ASSERT_TRUE(train.Spawn({RPL_CLI,           "train",
                           "--config",        config.string(),
                           "--out",           (dir_ / "run").string(),
                           "--publish-every", "1",
                           "--serve",         "127.0.0.1:0",
                           "--tls-ca",        server_tls.ca_file,
                           "--tls-cert",      server_tls.cert_file,
                           "--tls-key",       server_tls.key_file,
                           "--fleet",         "alpha",
                           "--signing-key",   private_key()},
                          (dir_ / "train.err").string()));
  const std::string address = train.WaitForLine("policy service listening on ", absl::Seconds(30));
  ASSERT_FALSE(address.empty()) << testing_process::ReadFile((dir_ / "train.err").string());

  auto trust = std::make_shared<actor::PolicyTrust>();
  auto key = VerifyingKey::Load(public_key());
  ASSERT_TRUE(key.ok()) << key.status();
  trust->keys.Add(*key);
  trust->require_signed = true;
  auto client = actor::PolicyClient::Create({.server_address = address,
                                             .vehicle_id = "a0-v1",
                                             .rpc_timeout = absl::Seconds(10),
                                             .trust = trust,
                                             .tls = DevTlsConfig(alpha(), "actor-a0")});
  ASSERT_TRUE(client.ok()) << client.status();
  // The first version appears once the first cycle has published.
  absl::StatusOr<actor::FetchedPolicy> got = absl::NotFoundError("nothing yet");
  for (const absl::Time give_up = absl::Now() + absl::Seconds(60);
       !got.ok() && absl::Now() < give_up && train.Running();) {
    got = (*client)->FetchLatest();
    if (!got.ok()) absl::SleepFor(absl::Milliseconds(50));
    train.ReadAvailable();
  }
  ASSERT_TRUE(got.ok()) << got.status() << "\n"
                        << testing_process::ReadFile((dir_ / "train.err").string());
  EXPECT_GE(got->version, 1u);
  EXPECT_TRUE(got->signature_verified);
  EXPECT_EQ(got->signing_key_id, key_id_);
  // Plaintext is refused.
  CliResult r = RunRpl(Fetch(address, "a0-v0"));
  EXPECT_EQ(r.code, 1) << r.out;

  train.Signal(SIGTERM);
  train.ReadToEnd(absl::Seconds(60));
  EXPECT_EQ(train.Wait(absl::Seconds(60)), 0)
      << testing_process::ReadFile((dir_ / "train.err").string());
  // The versions on disk are signed by the key: `rpl policy list --key` verifies them.
  r = RunRpl(absl::StrCat("policy list --store ", (dir_ / "run" / "policy_versions").string(),
                          " --key ", private_key()));
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("key " + key_id_));
  EXPECT_THAT(r.out, ::testing::Not(HasSubstr("unsigned")));
}

}  // namespace
}  // namespace rpl
