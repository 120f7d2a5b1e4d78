// The fleet's processes for tests: rpl-replay, rpl-learner and rpl-actor started from configs
// that the fixture completes with the keys it sets itself (addresses on `host_`:0, 127.0.0.1
// unless the test sets another, this test's DDS domain, the learner's replay address, the
// actors' policy address), in a temp directory of the test's own, with a short CSV route. Every
// process is killed when the fixture ends unless the test stopped it. The processes talk mutual
// TLS, as `rpl fleet up` runs them: StartReplay makes a dev-mode fleet CA and certificates
// (fleet "test", the server certificate also naming `host_`) in DIR/certs, StartActor issues
// each actor's certificate; TlsYaml() gives a config's tls section and ClientTls() a TlsConfig
// for in-test clients. Include after defining RPL_REPLAY, RPL_LEARNER and RPL_ACTOR.
#ifndef RPL_TESTS_LOCAL_FLEET_UTIL_H_
#define RPL_TESTS_LOCAL_FLEET_UTIL_H_

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/dev_certs.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl::testing_fleet {

class LocalFleetTest : public ::testing::Test {
 protected:
  // `route_s`, `cruise_mps`: the route's length and speed (accelerate for a fifth of it,
  // cruise, brake to a stop at 95 %).
  void SetUpFleet(const std::string& name, int route_s, double cruise_mps) {
    dir_ = std::filesystem::path(::testing::TempDir()) / absl::StrCat(name, "_", getpid());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    dds_config_ = testing_dds::UseLoopbackDdsConfig(name);
    domain_ = testing_dds::DomainIdForCurrentTest(name);
    std::ofstream route(route_path());
    route << "time_s,speed_mps\n";
    const double accel_end = 0.2 * route_s, cruise_end = 0.75 * route_s, stop = 0.95 * route_s;
    const double v_max = cruise_mps;
    for (int t = 0; t <= route_s; ++t) {
      const double v = t < accel_end    ? v_max * t / accel_end
                       : t < cruise_end ? v_max
                       : t < stop       ? v_max * (stop - t) / (stop - cruise_end)
                                        : 0.0;
      route << t << "," << v << "\n";
    }
  }
  void TearDown() override {
    std::filesystem::remove(dds_config_);
    if (!HasFailure()) std::filesystem::remove_all(dir_);
  }

  static constexpr char kFleet[] = "test";
  std::string route_path() const { return (dir_ / "route.csv").string(); }
  std::string certs_dir() const { return (dir_ / "certs").string(); }
  // The fleet CA and the server, learner and operator certificates, once (the server
  // certificate names `host_` too).
  void EnsureCerts() {
    if (std::filesystem::exists(dir_ / "certs" / "ca.key")) return;
    DevCertsOptions certs;
    certs.out_dir = certs_dir();
    certs.fleet = kFleet;
    if (host_ != "127.0.0.1") certs.ip_addresses = {host_};
    absl::Status s = WriteDevCerts(certs);
    ASSERT_TRUE(s.ok()) << s;
  }
  // A TlsConfig of the certificate pair `name` ("server", "learner", "operator", "actor-a0").
  TlsConfig ClientTls(const std::string& name) const { return DevTlsConfig(certs_dir(), name); }
  // A config's tls section presenting `name`'s pair (and `client`'s toward the replay).
  std::string TlsYaml(const std::string& name, const std::string& client = "") const {
    const TlsConfig t = ClientTls(name);
    std::string y = absl::StrCat("tls:\n  ca: ", t.ca_file, "\n  cert: ", t.cert_file,
                                 "\n  key: ", t.key_file, "\n");
    if (!client.empty()) {
      const TlsConfig c = ClientTls(client);
      absl::StrAppend(&y, "  client_cert: ", c.cert_file, "\n  client_key: ", c.key_file, "\n");
    }
    return y;
  }
  std::string Err(const std::string& name) const { return (dir_ / (name + ".err")).string(); }
  std::string Logs(const std::string& name) const { return testing_process::ReadFile(Err(name)); }

  // rpl-replay with `settings` (YAML keys besides addresses, domain and agent).
  void StartReplay(const std::string& settings) {
    EnsureCerts();
    const auto path = dir_ / "replay.yaml";
    std::ofstream(path) << "listen_address: " << host_ << ":0\nmetrics_address: " << host_
                        << ":0\n"
                        << "dds:\n  domain_id: " << domain_ << "\nagent: rpl\n"
                        << TlsYaml("server") << settings;
    replay_.Spawn({RPL_REPLAY, "--config", path.string()}, Err("replay"));
    replay_address_ = replay_.WaitForLine("listening on ", absl::Seconds(20));
    ASSERT_NE(replay_address_, "") << Logs("replay");
    replay_metrics_ = replay_.WaitForLine("metrics on ", absl::Seconds(5));
    ASSERT_NE(replay_metrics_, "") << Logs("replay");
  }

  // rpl-learner sampling the replay, with `settings` (besides addresses, out_dir and agent).
  // `listen_address` empty: `host_`:0. `log` names the stderr file (Logs(log)); a restart
  // passes the first run's policy_address_ and another log name.
  void StartLearner(const std::string& settings, const std::string& listen_address = "",
                    const std::string& log = "learner") {
    const auto path = dir_ / (log + ".yaml");
    std::ofstream(path) << "agent: rpl\nreplay_address: " << replay_address_ << "\n"
                        << "listen_address: "
                        << (listen_address.empty() ? host_ + ":0" : listen_address)
                        << "\nmetrics_address: " << host_ << ":0\n"
                        << "out_dir: " << (dir_ / "learner").string() << "\n"
                        << "fleet: " << kFleet << "\n"
                        << TlsYaml("server", "learner") << settings;
    learner_.Spawn({RPL_LEARNER, "--config", path.string()}, Err(log));
    policy_address_ = learner_.WaitForLine("listening on ", absl::Seconds(30));
    ASSERT_NE(policy_address_, "") << Logs(log);
    learner_metrics_ = learner_.WaitForLine("metrics on ", absl::Seconds(5));
    ASSERT_NE(learner_metrics_, "") << Logs(log);
  }

  // rpl-actor `id` with `vehicles` trucks on the route, watching the learner, with `settings`
  // (besides id, vehicles, addresses, domain, agent and routes). `launcher`: words put before
  // the binary (e.g. `ip netns exec NS env CYCLONEDDS_URI=FILE`); `metrics_host`: the host
  // of its metrics address (empty: `host_`).
  void StartActor(const std::string& id, int vehicles, const std::string& settings,
                  const std::vector<std::string>& launcher = {},
                  const std::string& metrics_host = "") {
    EnsureCerts();
    if (!std::filesystem::exists(dir_ / "certs" / ("actor-" + id + ".crt"))) {
      absl::Status s = IssueClientCert(certs_dir(), "actor-" + id, {kFleet, "actor", id});
      ASSERT_TRUE(s.ok()) << s;
    }
    const auto path = dir_ / ("actor-" + id + ".yaml");
    std::ofstream(path) << "actor_id: " << id << "\nvehicles: " << vehicles
                        << "\nagent: rpl\npolicy_address: " << policy_address_
                        << "\nmetrics_address: " << (metrics_host.empty() ? host_ : metrics_host)
                        << ":0\ndds:\n  domain_id: " << domain_
                        << "\nroutes: [" << route_path() << "]\n"
                        << TlsYaml("actor-" + id) << settings;
    std::vector<std::string> args = launcher;
    for (const std::string& a : {std::string(RPL_ACTOR), std::string("--config"), path.string()}) {
      args.push_back(a);
    }
    actors_.push_back(std::make_unique<testing_process::Child>());
    actors_.back()->Spawn(args, Err("actor-" + id));
    const std::string m = actors_.back()->WaitForLine("metrics on ", absl::Seconds(30));
    ASSERT_NE(m, "") << Logs("actor-" + id);
    actor_metrics_.push_back(m);
  }

  std::filesystem::path dir_;
  std::string host_ = "127.0.0.1";  // the address the processes bind (port 0)
  std::string dds_config_;
  int domain_ = 0;
  testing_process::Child replay_, learner_;
  std::vector<std::unique_ptr<testing_process::Child>> actors_;
  std::string replay_address_, replay_metrics_, policy_address_, learner_metrics_;
  std::vector<std::string> actor_metrics_;
};

}  // namespace rpl::testing_fleet

#endif  // RPL_TESTS_LOCAL_FLEET_UTIL_H_
