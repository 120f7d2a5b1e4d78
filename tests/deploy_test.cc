// deploy/: the Dockerfile, the docker-compose fleet, its Prometheus and Grafana files and the
// Kubernetes manifests agree with the code. No container runs here: the compose file is
// validated by docker-compose itself (offline), every binary a service runs is built, every file
// a service mounts or the Dockerfile copies exists, every service config loads with its binary
// (--check-config), the ports of the compose file, the Prometheus config, the Kubernetes
// manifests and the service configs are the same, the Cyclone DDS config creates a participant,
// `rpl health` (the health checks' probe) tells a serving replay service from a dead port, and
// the deployments run mutual TLS with signed versions: compose/pki.sh, run here as the compose
// file's rpl-pki service runs it, writes every TLS and key file each service's config and
// health check names (into the volume that service mounts), and those files serve: rpl-replay,
// rpl-learner and an rpl-actor with the compose configs over mutual TLS, each actor fetching
// its own vehicles' signed policy and nobody else's.
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "dds/dds.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"
#include "yaml-cpp/yaml.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing_process::Child;
using testing_process::ReadFile;

const fs::path kSource = RPL_SOURCE_DIR;
const fs::path kDeploy = kSource / "deploy";

// The binaries a service may run, by name, as built here.
const std::map<std::string, std::string>& Binaries() {
  static const auto* m = new std::map<std::string, std::string>{{"rpl", RPL_CLI},
                                                                {"rpl-replay", RPL_REPLAY},
                                                                {"rpl-learner", RPL_LEARNER},
                                                                {"rpl-actor", RPL_ACTOR}};
  return *m;
}

// The service configs: Kubernetes workload (and binary) -> its config file in deploy/compose/.
const std::map<std::string, std::string> kServiceConfigs = {
    {"rpl-replay", "replay.yaml"}, {"rpl-learner", "learner.yaml"}, {"rpl-actor", "actor.yaml"}};

// The actor services of the compose file: rpl-actor-0, rpl-actor-1, ...
bool IsActorService(const std::string& name) {
  return name.rfind("rpl-actor-", 0) == 0 && name.size() > 10 &&
         name.find_first_not_of("0123456789", 10) == std::string::npos;
}
// The binary a compose service runs: rpl-actor for rpl-actor-N, else the service's name.
std::string BinaryOf(const std::string& service) {
  return IsActorService(service) ? "rpl-actor" : service;
}

struct Result {
  int code = -1;
  std::string output;  // stdout and stderr together
};

// Runs args (args[0]: a path, or a name looked up in PATH) and collects its output.
Result RunCommand(const std::vector<std::string>& args) {
  const std::string out_path =
      (fs::path(::testing::TempDir()) / ("deploy_test_" + std::to_string(getpid()) + ".out"))
          .string();
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, 1);
      dup2(fd, 2);
    }
    execvp(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  Result r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.output = ReadFile(out_path);
  fs::remove(out_path);
  return r;
}

// The full path of `name` in PATH, or "".
std::string FindInPath(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    const fs::path p = fs::path(dir) / name;
    if (access(p.c_str(), X_OK) == 0) return p.string();
  }
  return "";
}

// A compose service with the keys of its `<<: *anchor` merge applied (yaml-cpp 0.7 leaves the
// merge key as an ordinary key; keys of the service itself win).
YAML::Node Merged(const YAML::Node& service) {
  YAML::Node out(YAML::NodeType::Map);
  if (const YAML::Node base = service["<<"]; base && base.IsMap()) {
    // An anchor may merge another (x-rpl-actor merges x-rpl-service).
    for (const auto& kv : Merged(base)) out[kv.first.as<std::string>()] = kv.second;
  }
  for (const auto& kv : service) {
    if (kv.first.as<std::string>() != "<<") out[kv.first.as<std::string>()] = kv.second;
  }
  return out;
}

YAML::Node ComposeServices() {
  const YAML::Node compose = YAML::LoadFile((kDeploy / "docker-compose.yml").string());
  return compose["services"];
}

// The compose services that run a service binary -> their config file in deploy/compose/.
std::map<std::string, std::string> ComposeServiceConfigs() {
  std::map<std::string, std::string> out = {{"rpl-replay", "replay.yaml"},
                                            {"rpl-learner", "learner.yaml"}};
  for (const auto& kv : ComposeServices()) {
    const std::string name = kv.first.as<std::string>();
    if (IsActorService(name)) out[name] = "actor.yaml";
  }
  return out;
}

std::vector<std::string> Strings(const YAML::Node& seq) {
  std::vector<std::string> out;
  if (seq && seq.IsSequence()) {
    for (const auto& n : seq) out.push_back(n.as<std::string>());
  }
  return out;
}

// The port of "host:port".
int PortOf(const std::string& address) {
  const size_t colon = address.rfind(':');
  return colon == std::string::npos ? -1 : std::stoi(address.substr(colon + 1));
}
std::string HostOf(const std::string& address) {
  const size_t colon = address.rfind(':');
  return colon == std::string::npos ? "" : address.substr(0, colon);
}

YAML::Node ServiceConfig(const std::string& file) {
  return YAML::LoadFile((kDeploy / "compose" / file).string());
}

// The value after `flag` in args, or "".
std::string FlagValue(const std::vector<std::string>& args, const std::string& flag) {
  for (size_t i = 0; i + 1 < args.size(); ++i) {
    if (args[i] == flag) return args[i + 1];
  }
  return "";
}

// A "volume:/target[:ro]" entry of a compose service.
struct Mount {
  std::string source;  // a named volume, or a path starting with . or /
  std::string target;
  bool read_only = false;
};
std::vector<Mount> Mounts(const YAML::Node& service) {
  std::vector<Mount> out;
  for (const std::string& v : Strings(Merged(service)["volumes"])) {
    Mount m;
    const size_t colon = v.find(':');
    m.source = v.substr(0, colon);
    const std::string rest = colon == std::string::npos ? "" : v.substr(colon + 1);
    m.target = rest.substr(0, rest.find(':'));
    m.read_only = rest.size() > m.target.size() && rest.substr(m.target.size()) == ":ro";
    out.push_back(m);
  }
  return out;
}

// The compose fleet's PKI made on this machine: compose/pki.sh run with the arguments and
// environment of the compose file's init service (the one running /etc/rpl/pki.sh), into a
// temporary directory, and where each of its named volumes lies here.
struct LocalPki {
  fs::path root;
  std::string service;                      // the init service
  std::map<std::string, fs::path> volumes;  // named volume -> its directory here
  std::map<std::string, std::string> env;   // the init service's environment
  std::string fleet;
  std::vector<std::string> actor_ids;
  Result run;  // pki.sh's exit code and output

  // `container_path` as service `name` sees it, on this machine: under one of its mounts of a
  // volume of the PKI (`*read_only` says whether that mount is read-only), else "".
  std::string Local(const std::string& name, const std::string& container_path,
                    bool* read_only = nullptr) const {
    for (const Mount& m : Mounts(ComposeServices()[name])) {
      if (!volumes.count(m.source)) continue;
      if (container_path.rfind(m.target + "/", 0) != 0) continue;
      if (read_only != nullptr) *read_only = m.read_only;
      return (volumes.at(m.source) / container_path.substr(m.target.size() + 1)).string();
    }
    return "";
  }
};

// `fresh` false: over what an earlier call of this test left (a restart of the fleet).
LocalPki MakeLocalPki(bool fresh = true) {
  LocalPki pki;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  pki.root = fs::path(::testing::TempDir()) /
             ("deploy_pki_" + std::string(info->name()) + "_" + std::to_string(getpid()));
  if (fresh) fs::remove_all(pki.root);
  std::vector<std::string> command;
  for (const auto& kv : ComposeServices()) {
    const std::vector<std::string> c = Strings(Merged(kv.second)["command"]);
    if (c.size() == 4 && c[0] == "sh" && c[1] == "/etc/rpl/pki.sh") {
      pki.service = kv.first.as<std::string>();
      command = c;
    }
  }
  if (pki.service.empty()) {
    ADD_FAILURE() << "no compose service runs /etc/rpl/pki.sh";
    return pki;
  }
  const YAML::Node s = ComposeServices()[pki.service];
  for (const auto& kv : s["environment"]) {
    pki.env[kv.first.as<std::string>()] = kv.second.as<std::string>();
  }
  pki.fleet = pki.env["RPL_FLEET"];
  std::stringstream ids(pki.env["RPL_ACTOR_IDS"]);
  for (std::string id; std::getline(ids, id, ',');) pki.actor_ids.push_back(id);
  const std::string pki_dir = command[2], out_dir = command[3];
  std::string script;
  for (const Mount& m : Mounts(s)) {
    if (m.target == "/etc/rpl/pki.sh") script = (kDeploy / m.source).lexically_normal().string();
    if (m.source[0] == '.' || m.source[0] == '/') continue;
    if (m.target == pki_dir) {
      pki.volumes[m.source] = pki.root / "pki";
    } else if (m.target.rfind(out_dir + "/", 0) == 0) {
      pki.volumes[m.source] = pki.root / "out" / m.target.substr(out_dir.size() + 1);
    } else {
      ADD_FAILURE() << pki.service << " mounts " << m.source << " outside " << pki_dir << " and "
                    << out_dir;
    }
  }
  EXPECT_FALSE(script.empty()) << pki.service << " does not mount compose/pki.sh";
  std::vector<std::string> args = {"env", std::string("RPL=") + RPL_CLI,
                                   "RPL_UID=" + std::to_string(getuid())};
  for (const auto& [k, v] : pki.env) args.push_back(k + "=" + v);
  for (const std::string& a :
       {std::string("sh"), script, (pki.root / "pki").string(), (pki.root / "out").string()}) {
    args.push_back(a);
  }
  pki.run = RunCommand(args);
  return pki;
}

// The file paths a service config names that the PKI has to provide: its tls section, the
// learner's signing key and the actors' trusted public keys (dotted key -> container path).
std::map<std::string, std::string> PkiPathsOf(const YAML::Node& config) {
  std::map<std::string, std::string> out;
  for (const char* k : {"ca", "cert", "key", "client_cert", "client_key"}) {
    if (config["tls"] && config["tls"][k])
      out[std::string("tls.") + k] = config["tls"][k].as<std::string>();
  }
  if (config["signing_key_path"])
    out["signing_key_path"] = config["signing_key_path"].as<std::string>();
  if (config["policy_public_keys"]) {
    const std::vector<std::string> keys = Strings(config["policy_public_keys"]);
    for (size_t i = 0; i < keys.size(); ++i) {
      out["policy_public_keys[" + std::to_string(i) + "]"] = keys[i];
    }
  }
  return out;
}

// `text` (a service config as deploy/compose/ or the ConfigMap holds it) as it runs in a
// container, on this machine: every PKI path replaced by `local(path)` (where that file is
// here; "" for none), and actor_id auto by `hostname` (what auto resolves to in the container)
// when set. Written to `out`; returns its path ("" after a test failure).
std::string RewriteConfig(const std::string& text,
                          const std::function<std::string(const std::string&)>& local,
                          const std::string& hostname, const fs::path& out) {
  YAML::Node config = YAML::Load(text);
  for (const auto& [key, path] : PkiPathsOf(config)) {
    const std::string here = local(path);
    if (here.empty()) {
      ADD_FAILURE() << out.stem() << ": " << key << " " << path << " is on none of its volumes";
      return "";
    }
    if (key.rfind("tls.", 0) == 0) {
      config["tls"][key.substr(4)] = here;
    } else if (key == "signing_key_path") {
      config[key] = here;
    } else {
      config["policy_public_keys"][std::stoi(key.substr(19))] = here;
    }
  }
  if (!hostname.empty()) {
    EXPECT_EQ(config["actor_id"].as<std::string>(), "auto");
    config["actor_id"] = hostname;
  }
  fs::create_directories(out.parent_path());
  YAML::Emitter e;
  e << config;
  std::ofstream(out) << e.c_str() << "\n";
  return out.string();
}

// RewriteConfig for compose service `name`, its files where pki's volumes are.
std::string LocalConfig(const LocalPki& pki, const std::string& name, const std::string& text) {
  const std::string hostname =
      IsActorService(name) ? Merged(ComposeServices()[name])["hostname"].as<std::string>() : "";
  return RewriteConfig(
      text, [&](const std::string& p) { return pki.Local(name, p); }, hostname,
      pki.root / "configs" / (name + ".yaml"));
}

TEST(DeployComposeTest, DockerComposeValidatesTheFile) {
  const std::string dc = FindInPath("docker-compose");
  if (dc.empty()) {
    GTEST_SKIP() << "docker-compose is not installed (scripts/setup.sh installs it): the compose "
                    "file was not validated by docker-compose";
  }
  const Result r = RunCommand({dc, "-f", (kDeploy / "docker-compose.yml").string(), "config"});
  ASSERT_EQ(r.code, 0) << r.output;
  // docker-compose's normalised form: the services and the scaled actors' settings survive.
  const YAML::Node normalised = YAML::Load(r.output);
  for (const char* s : {"rpl-pki", "rpl-replay", "rpl-learner", "rpl-actor-0", "rpl-actor-1",
                        "rpl-actor-2", "prometheus", "grafana"}) {
    EXPECT_TRUE(normalised["services"][s]) << s;
  }
  // The actors publish no fixed host port, set no container_name, and each has its own host
  // name (its actor id) and the shared alias Prometheus resolves.
  std::set<std::string> hostnames;
  for (const char* a : {"rpl-actor-0", "rpl-actor-1", "rpl-actor-2"}) {
    const YAML::Node actor = normalised["services"][a];
    EXPECT_FALSE(actor["ports"]) << a;
    EXPECT_FALSE(actor["container_name"]) << a;
    EXPECT_EQ(actor["image"].as<std::string>(),
              normalised["services"]["rpl-replay"]["image"].as<std::string>());
    EXPECT_EQ(actor["hostname"].as<std::string>(), a);
    EXPECT_EQ(Strings(actor["networks"]["rpl"]["aliases"]), std::vector<std::string>{"rpl-actor"});
    hostnames.insert(actor["hostname"].as<std::string>());
    EXPECT_EQ(actor["depends_on"]["rpl-pki"]["condition"].as<std::string>(),
              "service_completed_successfully")
        << a;
  }
  EXPECT_EQ(hostnames.size(), 3u);
  // The init service runs once, before the services that read its files.
  EXPECT_EQ(normalised["services"]["rpl-pki"]["restart"].as<std::string>(), "no");
  for (const char* s : {"rpl-replay", "rpl-learner"}) {
    EXPECT_EQ(normalised["services"][s]["depends_on"]["rpl-pki"]["condition"].as<std::string>(),
              "service_completed_successfully")
        << s;
  }
  const Result scaled =
      RunCommand({dc, "-f", (kDeploy / "docker-compose.yml").string(), "config", "--services"});
  EXPECT_EQ(scaled.code, 0) << scaled.output;
}

TEST(DeployComposeTest, EveryCommandIsABuiltBinaryWithItsConfig) {
  const YAML::Node services = ComposeServices();
  for (const auto& [name, file] : ComposeServiceConfigs()) {
    SCOPED_TRACE(name);
    const YAML::Node s = Merged(services[name]);
    ASSERT_TRUE(s.IsMap());
    EXPECT_EQ(s["image"].as<std::string>(), "rpl-powertrain:latest");
    EXPECT_EQ(s["build"]["dockerfile"].as<std::string>(), "deploy/Dockerfile");
    EXPECT_EQ(fs::canonical(kDeploy / s["build"]["context"].as<std::string>()),
              fs::canonical(kSource));
    const std::vector<std::string> command = Strings(s["command"]);
    ASSERT_GE(command.size(), 3u);
    EXPECT_EQ(command[0], BinaryOf(name));
    ASSERT_TRUE(Binaries().count(command[0])) << command[0];
    EXPECT_TRUE(fs::exists(Binaries().at(command[0]))) << Binaries().at(command[0]);
    EXPECT_EQ(FlagValue(command, "--config"), "/etc/rpl/" + file);
    // The health check runs the image's own `rpl health`.
    const std::vector<std::string> health = Strings(s["healthcheck"]["test"]);
    ASSERT_GE(health.size(), 3u);
    EXPECT_EQ(health[0], "CMD");
    EXPECT_EQ(health[1], "rpl");
    EXPECT_EQ(health[2], "health");
    EXPECT_EQ(s["environment"]["CYCLONEDDS_URI"].as<std::string>(),
              "file:///etc/rpl/cyclonedds.xml");
    EXPECT_TRUE(s["restart"]) << "no restart policy";
  }
  for (const char* other : {"rpl-pki", "prometheus", "grafana"}) {
    EXPECT_TRUE(services[other]["restart"]) << other;
  }
}

TEST(DeployComposeTest, EveryMountedFileExistsAndConfigsGoWhereTheCommandsReadThem) {
  const YAML::Node compose = YAML::LoadFile((kDeploy / "docker-compose.yml").string());
  std::set<std::string> named_volumes;
  for (const auto& kv : compose["volumes"]) named_volumes.insert(kv.first.as<std::string>());
  bool dashboards_mounted = false;
  for (const auto& kv : compose["services"]) {
    const std::string name = kv.first.as<std::string>();
    const YAML::Node s = Merged(kv.second);
    std::map<std::string, std::string> mounts;  // container path -> source
    for (const std::string& v : Strings(s["volumes"])) {
      SCOPED_TRACE(name + ": " + v);
      const size_t colon = v.find(':');
      ASSERT_NE(colon, std::string::npos);
      const std::string source = v.substr(0, colon);
      std::string target = v.substr(colon + 1);
      target = target.substr(0, target.find(':'));
      mounts[target] = source;
      if (source[0] != '.' && source[0] != '/') {
        EXPECT_TRUE(named_volumes.count(source)) << "undeclared volume " << source;
        continue;
      }
      const fs::path p = (kDeploy / source).lexically_normal();
      if (p == (kSource / "dashboards").lexically_normal()) {
        // dashboards/ (rpl-fleet.json) is the dashboard work's; the mount only has to point there.
        dashboards_mounted = true;
        if (fs::exists(p)) {
          EXPECT_TRUE(fs::exists(p / "rpl-fleet.json"));
        }
        continue;
      }
      EXPECT_TRUE(fs::exists(p)) << p;
    }
    if (ComposeServiceConfigs().count(name)) {
      const std::string file = ComposeServiceConfigs().at(name);
      EXPECT_EQ(mounts["/etc/rpl/" + file], "./compose/" + file) << name;
      EXPECT_EQ(mounts["/etc/rpl/cyclonedds.xml"], "./compose/cyclonedds.xml") << name;
    }
  }
  EXPECT_TRUE(dashboards_mounted);
  // State on volumes: the replay checkpoint's and the learner's out_dir directories.
  const YAML::Node services = compose["services"];
  auto volume_at = [&](const std::string& service, const std::string& dir) {
    for (const std::string& v : Strings(services[service]["volumes"])) {
      if (v.find(":" + dir) != std::string::npos && v[0] != '.') return true;
    }
    return false;
  };
  const fs::path ckpt = ServiceConfig("replay.yaml")["checkpoint"]["path"].as<std::string>();
  EXPECT_TRUE(volume_at("rpl-replay", ckpt.parent_path().string())) << ckpt;
  EXPECT_TRUE(volume_at("rpl-learner", ServiceConfig("learner.yaml")["out_dir"].as<std::string>()));
  // Grafana's provisioning reads the mounted dashboards and the Prometheus service.
  const YAML::Node provider =
      YAML::LoadFile((kDeploy / "grafana/provisioning/dashboards/rpl.yaml").string());
  EXPECT_EQ(provider["providers"][0]["options"]["path"].as<std::string>(),
            "/etc/grafana/dashboards");
  const YAML::Node datasource =
      YAML::LoadFile((kDeploy / "grafana/provisioning/datasources/prometheus.yaml").string());
  EXPECT_EQ(datasource["datasources"][0]["url"].as<std::string>(), "http://prometheus:9090");
  EXPECT_EQ(datasource["datasources"][0]["uid"].as<std::string>(), "prometheus");
}

TEST(DeployComposeTest, EveryServiceConfigLoadsWithItsBinary) {
  // With the files of the PKI where the service's volumes put them (--check-config loads and
  // checks every TLS file and trusted key, and an actor's certificate against its id).
  const LocalPki pki = MakeLocalPki();
  ASSERT_EQ(pki.run.code, 0) << pki.run.output;
  for (const auto& [name, file] : ComposeServiceConfigs()) {
    const std::string config =
        LocalConfig(pki, name, ReadFile((kDeploy / "compose" / file).string()));
    ASSERT_FALSE(config.empty()) << name;
    const Result r =
        RunCommand({Binaries().at(BinaryOf(name)), "--config", config, "--check-config"});
    EXPECT_EQ(r.code, 0) << name << ": " << r.output;
    EXPECT_THAT(r.output, HasSubstr("config ok")) << name;
    EXPECT_THAT(r.output, HasSubstr("TLS (ca ")) << name;
    if (IsActorService(name)) {
      // actor_id auto is the container's host name, whose certificate the actor has.
      EXPECT_THAT(r.output, HasSubstr("actor " + name + ":"));
      EXPECT_THAT(r.output, HasSubstr("trusted keys 1 (signed only)"));
    }
  }
  fs::remove_all(pki.root);
  // --check-config rejects what the binary would reject at start, with exit code 2.
  const fs::path bad =
      fs::path(::testing::TempDir()) / ("deploy_bad_" + std::to_string(getpid()) + ".yaml");
  std::ofstream(bad) << "replay_address: rpl-replay:50051\nbogus_key: 1\n";
  for (const auto& [name, file] : kServiceConfigs) {
    const Result r = RunCommand({Binaries().at(name), "--config", bad.string(), "--check-config"});
    EXPECT_EQ(r.code, 2) << name << ": " << r.output;
    EXPECT_THAT(r.output, HasSubstr("unknown key")) << name;
  }
  fs::remove(bad);
}

TEST(DeployComposeTest, PortsAgreeAcrossComposeConfigsAndPrometheus) {
  const YAML::Node services = ComposeServices();
  const YAML::Node replay = ServiceConfig("replay.yaml");
  const YAML::Node learner = ServiceConfig("learner.yaml");
  const YAML::Node actor = ServiceConfig("actor.yaml");
  const int replay_port = PortOf(replay["listen_address"].as<std::string>());
  const int policy_port = PortOf(learner["listen_address"].as<std::string>());
  const std::map<std::string, int> metrics_port = {
      {"rpl-replay", PortOf(replay["metrics_address"].as<std::string>())},
      {"rpl-learner", PortOf(learner["metrics_address"].as<std::string>())},
      {"rpl-actor", PortOf(actor["metrics_address"].as<std::string>())}};
  EXPECT_EQ(replay_port, 50051);
  EXPECT_EQ(policy_port, 50052);
  for (const auto& [name, port] : metrics_port) EXPECT_EQ(port, 9464) << name;
  // Services listen on every interface of their container, on fixed ports.
  for (const YAML::Node* c : {&replay, &learner, &actor}) {
    EXPECT_EQ(HostOf((*c)["metrics_address"].as<std::string>()), "0.0.0.0");
  }
  EXPECT_EQ(HostOf(replay["listen_address"].as<std::string>()), "0.0.0.0");
  EXPECT_EQ(HostOf(learner["listen_address"].as<std::string>()), "0.0.0.0");
  // The learner samples the replay service and the actors watch the learner, by service name.
  EXPECT_EQ(learner["replay_address"].as<std::string>(),
            "rpl-replay:" + std::to_string(replay_port));
  EXPECT_EQ(actor["policy_address"].as<std::string>(),
            "rpl-learner:" + std::to_string(policy_port));
  EXPECT_EQ(actor["actor_id"].as<std::string>(), "auto");
  // One DDS domain and topic, one agent, one sequence length and discount.
  EXPECT_EQ(replay["dds"]["domain_id"].as<int>(), actor["dds"]["domain_id"].as<int>());
  EXPECT_EQ(replay["dds"]["topic"].as<std::string>(), actor["dds"]["topic"].as<std::string>());
  EXPECT_EQ(replay["agent"].as<std::string>(), learner["agent"].as<std::string>());
  EXPECT_EQ(replay["agent"].as<std::string>(), actor["agent"].as<std::string>());
  EXPECT_EQ(replay["sequence_length"].as<int>(), learner["sequence_length"].as<int>());
  EXPECT_EQ(replay["discount"].as<double>(), learner["mpo"]["discount"].as<double>());

  // The compose file: exposed ports, published ports, and the ports the health checks probe.
  const std::map<std::string, std::vector<int>> serves = {
      {"rpl-replay", {replay_port, metrics_port.at("rpl-replay")}},
      {"rpl-learner", {policy_port, metrics_port.at("rpl-learner")}},
      {"rpl-actor", {metrics_port.at("rpl-actor")}}};
  for (const auto& [service, file] : ComposeServiceConfigs()) {
    const std::string name = BinaryOf(service);
    const std::vector<int>& ports = serves.at(name);
    SCOPED_TRACE(service);
    const YAML::Node s = Merged(services[service]);
    std::set<int> exposed;
    for (const std::string& e : Strings(s["expose"])) exposed.insert(std::stoi(e));
    EXPECT_EQ(exposed, std::set<int>(ports.begin(), ports.end()));
    for (const std::string& p : Strings(s["ports"])) {
      EXPECT_EQ(PortOf(p), ports[0]) << p;  // published: the gRPC port only
    }
    const std::vector<std::string> health = Strings(s["healthcheck"]["test"]);
    const std::string grpc = FlagValue(health, "--grpc");
    const std::string metrics = FlagValue(health, "--metrics");
    if (name != "rpl-actor") {
      EXPECT_EQ(PortOf(grpc), ports[0]);
    } else {
      EXPECT_EQ(grpc, "");
    }
    EXPECT_EQ(PortOf(metrics), metrics_port.at(name));
  }
  // Prometheus scrapes every service on its metrics port; the actors by DNS service discovery
  // of their shared alias.
  const YAML::Node prom = YAML::LoadFile((kDeploy / "prometheus/prometheus.yml").string());
  std::map<std::string, YAML::Node> jobs;
  for (const auto& j : prom["scrape_configs"]) {
    jobs.emplace(j["job_name"].as<std::string>(), YAML::Node(j));
  }
  for (const char* job : {"rpl-replay", "rpl-learner"}) {
    ASSERT_TRUE(jobs.count(job)) << job;
    const std::string target = jobs[job]["static_configs"][0]["targets"][0].as<std::string>();
    EXPECT_EQ(target, std::string(job) + ":" + std::to_string(metrics_port.at(job)));
  }
  ASSERT_TRUE(jobs.count("rpl-actor"));
  const YAML::Node dns = jobs["rpl-actor"]["dns_sd_configs"][0];
  EXPECT_EQ(dns["type"].as<std::string>(), "A");
  EXPECT_EQ(dns["port"].as<int>(), metrics_port.at("rpl-actor"));
  EXPECT_EQ(Strings(dns["names"]), std::vector<std::string>{"rpl-actor"});
  const std::string promtool = FindInPath("promtool");
  if (!promtool.empty()) {
    const Result r =
        RunCommand({promtool, "check", "config", (kDeploy / "prometheus/prometheus.yml").string()});
    EXPECT_EQ(r.code, 0) << r.output;
  }
}

// The file's text, with XML comments removed.
std::string XmlWithoutComments(const fs::path& p) {
  return std::regex_replace(ReadFile(p.string()), std::regex("<!--[\\s\\S]*?-->"), "");
}

TEST(DeployComposeTest, CycloneConfigIsUnicastToTheReplayAndCreatesAParticipant) {
  const fs::path xml = kDeploy / "compose/cyclonedds.xml";
  const std::string text = XmlWithoutComments(xml);
  EXPECT_THAT(text, HasSubstr("<AllowMulticast>false</AllowMulticast>"));
  EXPECT_THAT(text, HasSubstr("<ParticipantIndex>auto</ParticipantIndex>"));
  std::smatch m;
  ASSERT_TRUE(std::regex_search(text, m, std::regex("<MaxAutoParticipantIndex>(\\d+)<")));
  EXPECT_GE(std::stoi(m[1]), 50);
  std::vector<std::string> peers;
  const std::regex peer_re("<Peer address=\"([^\"]+)\"");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), peer_re);
       it != std::sregex_iterator(); ++it) {
    peers.push_back((*it)[1]);
  }
  ASSERT_EQ(peers, std::vector<std::string>{"rpl-replay-dds"});
  // The peer name is the replay container's network alias.
  const YAML::Node replay = ComposeServices()["rpl-replay"];
  EXPECT_EQ(Strings(replay["networks"]["rpl"]["aliases"]), peers);

  // Cyclone accepts the file (an unknown element fails dds_create_participant; a peer name that
  // does not resolve here is only a warning). In a child: CYCLONEDDS_URI is read once a process.
  const pid_t pid = fork();
  if (pid == 0) {
    setenv("CYCLONEDDS_URI", ("file://" + xml.string()).c_str(), 1);
    const dds_entity_t p =
        dds_create_participant(testing_dds::DomainIdForCurrentTest("cdds"), nullptr, nullptr);
    _exit(p > 0 ? 0 : 1);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "Cyclone rejected " << xml;
}

// Dockerfile instructions, continuation lines joined.
std::vector<std::string> DockerfileInstructions() {
  std::ifstream in(kDeploy / "Dockerfile");
  std::vector<std::string> out;
  std::string current;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    const bool more = !line.empty() && line.back() == '\\';
    if (more) line.pop_back();
    current += line + " ";
    if (!more) {
      out.push_back(current);
      current.clear();
    }
  }
  return out;
}

std::vector<std::string> Words(const std::string& s) {
  std::stringstream in(s);
  std::vector<std::string> out;
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

TEST(DeployDockerfileTest, CopySourcesExistAndTheBinariesAreTheBuiltTargets) {
  std::set<std::string> froms;
  std::vector<std::string> copied;
  std::string build_run, runtime_env;
  for (const std::string& ins : DockerfileInstructions()) {
    const std::vector<std::string> w = Words(ins);
    if (w.empty()) continue;
    if (w[0] == "FROM") froms.insert(w[1]);
    if (w[0] == "COPY" && ins.find("--from=") == std::string::npos) {
      for (size_t i = 1; i + 1 < w.size(); ++i) copied.push_back(w[i]);
    }
    if (w[0] == "RUN" && ins.find("cmake -S") != std::string::npos) build_run = ins;
    if (w[0] == "ENV") runtime_env += ins;
  }
  EXPECT_TRUE(froms.count("debian:bookworm")) << "build stage";
  EXPECT_TRUE(froms.count("debian:bookworm-slim")) << "runtime stage";
  ASSERT_FALSE(copied.empty());
  for (const std::string& c : copied) EXPECT_TRUE(fs::exists(kSource / c)) << c;
  // Everything the top-level CMakeLists.txt adds is copied into the build stage.
  const std::string cmake = ReadFile((kSource / "CMakeLists.txt").string());
  const std::regex subdir_re("add_subdirectory\\((\\w+)\\)");
  for (auto it = std::sregex_iterator(cmake.begin(), cmake.end(), subdir_re);
       it != std::sregex_iterator(); ++it) {
    const std::string dir = (*it)[1];
    EXPECT_NE(std::find(copied.begin(), copied.end(), dir + "/"), copied.end()) << dir;
  }
  EXPECT_NE(std::find(copied.begin(), copied.end(), "scripts/setup.sh"), copied.end());
  // Portable: no -march=native, no tests.
  EXPECT_THAT(build_run, HasSubstr("-DRPL_NATIVE=OFF"));
  EXPECT_THAT(build_run, HasSubstr("-DRPL_BUILD_TESTS=OFF"));
  // The binaries are installed from where CMake builds them.
  for (const auto& [name, built] : Binaries()) {
    const std::string rel = fs::path(built).lexically_relative(RPL_BINARY_DIR).string();
    EXPECT_THAT(build_run, HasSubstr("build/" + rel)) << name;
  }
  EXPECT_THAT(runtime_env, HasSubstr("RPL_DATA_DIR=/usr/share/rpl/data"));
}

// The other spelling of a library path under usrmerge (/usr/lib/... <-> /lib/...), which is
// the one dpkg may know it by.
std::string OtherUsrMergePath(const std::string& path) {
  if (path.rfind("/usr/lib/", 0) == 0) return path.substr(4);
  if (path.rfind("/lib/", 0) == 0) return "/usr" + path;
  return path;
}

TEST(DeployDockerfileTest, RuntimePackagesCoverTheBinariesLibraries) {
  // Every shared library the built binaries load belongs to a Debian package that the runtime
  // stage installs (or that the base image has, or that an installed one depends on).
  std::string install;
  for (const std::string& ins : DockerfileInstructions()) {
    if (ins.find("apt-get install") != std::string::npos) install = ins;
  }
  ASSERT_FALSE(install.empty());
  const std::vector<std::string> w = Words(install);
  std::set<std::string> packages(w.begin(), w.end());
  for (const char* base : {"libc6", "libgcc-s1", "zlib1g", "libstdc++6"}) packages.insert(base);
  if (FindInPath("ldd").empty() || FindInPath("dpkg-query").empty()) {
    GTEST_SKIP() << "no ldd / dpkg-query to map libraries to packages";
  }
  // Dependencies of the installed packages (apt-cache depends on Debian 12).
  const std::set<std::string> pulled_in = {
      "libgrpc29",         "libabsl20220623",       "libc-ares2",
      "libre2-9",          "libiceoryx-binding-c2", "libiceoryx-posh2",
      "libiceoryx-hoofs2", "libiceoryx-platform2",  "libacl1",
      "libcivetweb1"};
  // Library path (as ldd prints it) -> the binaries that load it.
  std::map<std::string, std::set<std::string>> libs;
  for (const auto& [name, built] : Binaries()) {
    const Result ldd = RunCommand({"ldd", built});
    ASSERT_EQ(ldd.code, 0) << ldd.output;
    EXPECT_THAT(ldd.output, ::testing::Not(HasSubstr("not found"))) << name;
    std::stringstream lines(ldd.output);
    for (std::string line; std::getline(lines, line);) {
      const size_t arrow = line.find("=> /");
      if (arrow == std::string::npos) continue;
      libs[line.substr(arrow + 3, line.find(" (", arrow) - arrow - 3)].insert(name);
    }
  }
  ASSERT_FALSE(libs.empty());
  // One dpkg-query for every spelling of every library (the real file, the link, usrmerge).
  std::map<std::string, std::vector<std::string>> spellings;
  std::vector<std::string> query = {"dpkg-query", "-S"};
  for (const auto& [lib, users] : libs) {
    std::error_code ec;
    const std::string real = fs::canonical(lib, ec).string();
    for (const std::string& p : {lib, OtherUsrMergePath(lib), real, OtherUsrMergePath(real)}) {
      if (p.empty()) continue;
      spellings[lib].push_back(p);
      query.push_back(p);
    }
  }
  const Result owners = RunCommand(query);      // exit 1 when some spelling is unknown: expected
  std::map<std::string, std::string> owner_of;  // path -> package
  std::stringstream lines(owners.output);
  for (std::string line; std::getline(lines, line);) {
    const size_t sep = line.find(": /");
    if (sep == std::string::npos || line.rfind("dpkg-query:", 0) == 0) continue;
    std::string package = line.substr(0, line.find_first_of(":,"));
    owner_of[line.substr(sep + 2)] = package;
  }
  for (const auto& [lib, users] : libs) {
    std::string owner;
    for (const std::string& p : spellings[lib]) {
      if (owner_of.count(p)) owner = owner_of[p];
    }
    const std::string who = *users.begin();
    if (owner.empty()) {
      ADD_FAILURE() << who << ": no Debian package owns " << lib;
      continue;
    }
    EXPECT_TRUE(packages.count(owner) || pulled_in.count(owner))
        << who << " loads " << lib << " from " << owner
        << ", which the runtime stage does not install";
  }
}

// Every document of every Kubernetes manifest.
std::vector<std::pair<std::string, YAML::Node>> K8sDocuments() {
  std::vector<std::pair<std::string, YAML::Node>> out;
  for (const auto& e : fs::directory_iterator(kDeploy / "k8s")) {
    if (e.path().extension() != ".yaml") continue;
    for (const YAML::Node& d : YAML::LoadAllFromFile(e.path().string())) {
      out.emplace_back(e.path().filename().string(), d);
    }
  }
  return out;
}

TEST(DeployK8sTest, ManifestsParseWithKnownKindsAndTheKustomizationListsThem) {
  const std::map<std::string, std::string> api = {
      {"Namespace", "v1"},       {"ConfigMap", "v1"},
      {"Service", "v1"},         {"StatefulSet", "apps/v1"},
      {"Deployment", "apps/v1"}, {"Kustomization", "kustomize.config.k8s.io/v1beta1"}};
  std::set<std::string> files, listed, kinds;
  for (const auto& [file, d] : K8sDocuments()) {
    SCOPED_TRACE(file);
    ASSERT_TRUE(d.IsMap());
    ASSERT_TRUE(d["apiVersion"] && d["kind"]);
    const std::string kind = d["kind"].as<std::string>();
    ASSERT_TRUE(api.count(kind)) << kind;
    EXPECT_EQ(d["apiVersion"].as<std::string>(), api.at(kind));
    kinds.insert(kind);
    if (kind == "Kustomization") {
      for (const std::string& r : Strings(d["resources"])) listed.insert(r);
      continue;
    }
    files.insert(file);
    ASSERT_TRUE(d["metadata"]["name"]) << kind;
    if (kind != "Namespace") {
      EXPECT_EQ(d["metadata"]["namespace"].as<std::string>(), "rpl") << kind;
    }
    if (kind == "StatefulSet" || kind == "Deployment") {
      const YAML::Node t = d["spec"]["template"];
      for (const auto& kv : d["spec"]["selector"]["matchLabels"]) {
        EXPECT_EQ(t["metadata"]["labels"][kv.first.as<std::string>()].as<std::string>(),
                  kv.second.as<std::string>());
      }
      EXPECT_EQ(t["metadata"]["annotations"]["prometheus.io/scrape"].as<std::string>(), "true");
      EXPECT_EQ(t["metadata"]["annotations"]["prometheus.io/port"].as<std::string>(), "9464");
    }
  }
  EXPECT_EQ(files, listed);
  EXPECT_TRUE(kinds.count("StatefulSet") && kinds.count("Service"));
}

TEST(DeployK8sTest, ConfigMapHoldsTheComposeConfigsAndTheyLoad) {
  YAML::Node cm;
  for (const auto& [file, d] : K8sDocuments()) {
    if (d["kind"].as<std::string>() == "ConfigMap") cm = d;
  }
  ASSERT_TRUE(cm);
  const fs::path dir = fs::path(::testing::TempDir()) / ("deploy_k8s_" + std::to_string(getpid()));
  fs::create_directories(dir);
  for (const char* f : {"replay.yaml", "learner.yaml", "actor.yaml", "cyclonedds.xml"}) {
    ASSERT_TRUE(cm["data"][f]) << f;
    const std::string text = cm["data"][f].as<std::string>();
    EXPECT_EQ(text, ReadFile((kDeploy / "compose" / f).string()))
        << f << " differs from deploy/compose/" << f;
    std::ofstream(dir / f) << text;
  }
  fs::remove_all(dir);
  // As the pods run them: the Secrets of kustomization.yaml's secretGenerator made from
  // compose/pki.sh's files, the init containers that copy from them run here (paths mapped),
  // each container's mounts mapped: every config loads with its binary.
  const LocalPki pki = MakeLocalPki();
  ASSERT_EQ(pki.run.code, 0) << pki.run.output;
  YAML::Node kustomization;
  for (const auto& [file, d] : K8sDocuments()) {
    if (d["kind"].as<std::string>() == "Kustomization") kustomization = d;
  }
  std::map<std::string, fs::path> secrets;  // Secret name -> its files here
  for (const auto& g : kustomization["secretGenerator"]) {
    const std::string name = g["name"].as<std::string>();
    secrets[name] = pki.root / "secrets" / name;
    fs::create_directories(secrets[name]);
    for (const std::string& f : Strings(g["files"])) {
      ASSERT_EQ(f.rfind("pki/", 0), 0u) << f << ": not under deploy/k8s/pki/";
      const fs::path made = pki.root / "pki" / f.substr(4);
      ASSERT_TRUE(fs::exists(made)) << name << ": compose/pki.sh makes no " << f;
      fs::copy_file(made, secrets[name] / made.filename());
    }
  }
  for (const auto& [file, d] : K8sDocuments()) {
    const std::string kind = d["kind"].as<std::string>();
    if (kind != "StatefulSet" && kind != "Deployment") continue;
    const std::string workload = d["metadata"]["name"].as<std::string>();
    SCOPED_TRACE(workload);
    ASSERT_TRUE(kServiceConfigs.count(workload));
    const YAML::Node pod = d["spec"]["template"]["spec"];
    const std::string pod_name = workload + "-0";
    // Pod volumes here: Secrets from the generator, emptyDirs fresh.
    std::map<std::string, fs::path> volumes;
    for (const auto& v : pod["volumes"]) {
      const std::string name = v["name"].as<std::string>();
      if (v["secret"]) {
        const std::string secret = v["secret"]["secretName"].as<std::string>();
        ASSERT_TRUE(secrets.count(secret)) << "Secret " << secret << " is not generated";
        volumes[name] = secrets[secret];
      } else if (v["emptyDir"]) {
        volumes[name] = pki.root / "pods" / pod_name / name;
        fs::create_directories(volumes[name]);
      }
    }
    // mountPath -> directory here, longest first (so that no path is replaced by a prefix).
    auto mounts_of = [&](const YAML::Node& c) {
      std::vector<std::pair<std::string, fs::path>> out;
      for (const auto& m : c["volumeMounts"]) {
        const std::string v = m["name"].as<std::string>();
        if (volumes.count(v)) out.emplace_back(m["mountPath"].as<std::string>(), volumes[v]);
      }
      std::sort(out.begin(), out.end(),
                [](const auto& a, const auto& b) { return a.first.size() > b.first.size(); });
      return out;
    };
    for (const auto& init : pod["initContainers"]) {
      std::vector<std::string> c = Strings(init["command"]);
      if (c.size() != 3 || c[0] != "sh" || c[2].find("until ") != std::string::npos) continue;
      std::string script = c[2];
      for (const auto& [path, here] : mounts_of(init)) {
        script = std::regex_replace(script, std::regex(path), here.string());
      }
      script = std::regex_replace(script, std::regex("\\$\\(hostname\\)"), pod_name);
      const Result r = RunCommand({"sh", "-c", script});
      ASSERT_EQ(r.code, 0) << init["name"] << ": " << script << "\n" << r.output;
    }
    const auto mounts = mounts_of(pod["containers"][0]);
    const std::string config = RewriteConfig(
        cm["data"][kServiceConfigs.at(workload)].as<std::string>(),
        [&](const std::string& p) -> std::string {
          for (const auto& [path, here] : mounts) {
            if (p.rfind(path + "/", 0) == 0) return (here / p.substr(path.size() + 1)).string();
          }
          return "";
        },
        workload == "rpl-actor" ? pod_name : "", pki.root / "configs" / (workload + ".yaml"));
    ASSERT_FALSE(config.empty());
    const Result r = RunCommand({Binaries().at(workload), "--config", config, "--check-config"});
    EXPECT_EQ(r.code, 0) << r.output;
    EXPECT_THAT(r.output, HasSubstr("TLS (ca "));
    // The learner's signing key in memory with mode 0600 (the learner refuses a looser one).
    if (workload == "rpl-learner") {
      const std::string key = YAML::LoadFile(config)["signing_key_path"].as<std::string>();
      ASSERT_TRUE(fs::exists(key)) << key;
      EXPECT_EQ(fs::status(key).permissions() & fs::perms::all,
                fs::perms::owner_read | fs::perms::owner_write);
    }
    // An actor pod holds its own pair only, not the other actors' or the signing key.
    if (workload == "rpl-actor") {
      for (const auto& [path, here] : mounts) {
        for (const auto& e : fs::directory_iterator(here)) {
          const std::string f = e.path().filename().string();
          if (here == secrets["rpl-tls-actors"]) continue;
          EXPECT_TRUE(f == "ca.crt" || f == "actor.crt" || f == "actor.key" ||
                      f == "policy_signing_key.pub.pem" || path == "/etc/rpl")
              << path << "/" << f;
        }
      }
    }
  }
  fs::remove_all(pki.root);
}

TEST(DeployK8sTest, WorkloadsRunBuiltBinariesOnTheConfigsPorts) {
  const std::map<std::string, int> grpc = {
      {"rpl-replay", PortOf(ServiceConfig("replay.yaml")["listen_address"].as<std::string>())},
      {"rpl-learner", PortOf(ServiceConfig("learner.yaml")["listen_address"].as<std::string>())}};
  std::map<std::string, YAML::Node> services;
  std::map<std::string, YAML::Node> workloads;
  for (const auto& [file, d] : K8sDocuments()) {
    const std::string kind = d["kind"].as<std::string>();
    if (kind == "Service") services[d["metadata"]["name"].as<std::string>()] = d;
    if (kind == "StatefulSet" || kind == "Deployment") {
      workloads[d["metadata"]["name"].as<std::string>()] = d;
    }
  }
  for (const auto& [name, file] : kServiceConfigs) {
    SCOPED_TRACE(name);
    ASSERT_TRUE(workloads.count(name));
    const YAML::Node pod = workloads[name]["spec"]["template"]["spec"];
    const YAML::Node c = pod["containers"][0];
    const std::vector<std::string> command = Strings(c["command"]);
    ASSERT_FALSE(command.empty());
    EXPECT_EQ(command[0], name);
    EXPECT_TRUE(fs::exists(Binaries().at(command[0])));
    EXPECT_EQ(FlagValue(command, "--config"), "/etc/rpl/" + file);
    EXPECT_EQ(c["volumeMounts"][0]["mountPath"].as<std::string>(), "/etc/rpl");
    EXPECT_EQ(pod["volumes"][0]["configMap"]["name"].as<std::string>(), "rpl-config");
    EXPECT_TRUE(pod["securityContext"]["runAsNonRoot"].as<bool>());
    std::map<std::string, int> ports;
    for (const auto& p : c["ports"])
      ports[p["name"].as<std::string>()] = p["containerPort"].as<int>();
    EXPECT_EQ(ports["metrics"], 9464);
    if (grpc.count(name)) {
      const int port = grpc.at(name);
      // The kubelet's gRPC probe cannot present a client certificate: `rpl health` over
      // mutual TLS with the operator certificate of the Secret the pod mounts.
      const std::vector<std::string> probe = Strings(c["readinessProbe"]["exec"]["command"]);
      ASSERT_GE(probe.size(), 3u);
      EXPECT_EQ(probe[0], "rpl");
      EXPECT_EQ(probe[1], "health");
      EXPECT_EQ(PortOf(FlagValue(probe, "--grpc")), port);
      EXPECT_EQ(FlagValue(probe, "--tls-cert"), "/var/lib/rpl/tls/operator.crt");
      EXPECT_EQ(FlagValue(probe, "--tls-key"), "/var/lib/rpl/tls/operator.key");
      EXPECT_EQ(FlagValue(probe, "--tls-ca"), "/var/lib/rpl/tls/ca.crt");
      // The in-cluster Service of the same name as in compose, on the same port.
      ASSERT_TRUE(services.count(name));
      bool found = false;
      for (const auto& p : services[name]["spec"]["ports"]) {
        if (p["port"].as<int>() == port) found = true;
      }
      EXPECT_TRUE(found) << "Service " << name << " lacks port " << port;
    }
  }
  // The DDS peer: a headless Service selecting the replay pod.
  ASSERT_TRUE(services.count("rpl-replay-dds"));
  EXPECT_EQ(services["rpl-replay-dds"]["spec"]["clusterIP"].as<std::string>(), "None");
  EXPECT_EQ(workloads["rpl-replay"]["spec"]["serviceName"].as<std::string>(), "rpl-replay-dds");
  // Every StatefulSet is governed by a headless Service.
  for (const char* set : {"rpl-replay", "rpl-learner"}) {
    const std::string governing = workloads[set]["spec"]["serviceName"].as<std::string>();
    ASSERT_TRUE(services.count(governing)) << set;
    EXPECT_EQ(services[governing]["spec"]["clusterIP"].as<std::string>(), "None") << set;
  }
  // The vehicles' endpoint outside the cluster.
  ASSERT_TRUE(services.count("rpl-policy-api"));
  EXPECT_EQ(services["rpl-policy-api"]["spec"]["ports"][0]["port"].as<int>(),
            grpc.at("rpl-learner"));
  // The state on persistent volumes.
  EXPECT_TRUE(workloads["rpl-replay"]["spec"]["volumeClaimTemplates"]);
  EXPECT_TRUE(workloads["rpl-learner"]["spec"]["volumeClaimTemplates"]);
}

TEST(DeployHealthTest, RplHealthTellsAServingReplayServiceFromADeadPort) {
  const std::string dds = testing_dds::UseLoopbackDdsConfig("rpl_deploy_health_dds");
  const fs::path dir =
      fs::path(::testing::TempDir()) / ("deploy_health_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path config = dir / "replay.yaml";
  std::ofstream(config) << "listen_address: 127.0.0.1:0\nmetrics_address: 127.0.0.1:0\n"
                        << "dds:\n  domain_id: " << testing_dds::DomainIdForCurrentTest("health")
                        << "\n  topic: deploy_health\n";
  Child replay;
  ASSERT_TRUE(
      replay.Spawn({RPL_REPLAY, "--config", config.string()}, (dir / "replay.err").string()));
  const std::string grpc = replay.WaitForLine("listening on ", absl::Seconds(30));
  const std::string metrics = replay.WaitForLine("metrics on ", absl::Seconds(10));
  ASSERT_FALSE(grpc.empty()) << ReadFile((dir / "replay.err").string());
  ASSERT_FALSE(metrics.empty());

  Result r = RunCommand({RPL_CLI, "health", "--grpc", grpc, "--metrics", metrics});
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("SERVING"));
  r = RunCommand({RPL_CLI, "health", "--grpc", grpc, "--service", "rpl.v1.ReplayService"});
  EXPECT_EQ(r.code, 0) << r.output;
  r = RunCommand({RPL_CLI, "health", "--metrics", metrics});
  EXPECT_EQ(r.code, 0) << r.output;
  // gRPC on the metrics port and HTTP on the gRPC port are not healthy.
  r = RunCommand({RPL_CLI, "health", "--grpc", metrics, "--timeout", "2"});
  EXPECT_EQ(r.code, 1) << r.output;
  r = RunCommand({RPL_CLI, "health", "--metrics", grpc, "--timeout", "2"});
  EXPECT_EQ(r.code, 1) << r.output;
  r = RunCommand({RPL_CLI, "health", "--grpc", grpc, "--service", "no.such.Service"});
  EXPECT_EQ(r.code, 1) << r.output;

  replay.Signal(SIGTERM);
  EXPECT_EQ(replay.Wait(absl::Seconds(30)), 0);
  // Nothing listens any more.
  r = RunCommand({RPL_CLI, "health", "--grpc", grpc, "--metrics", metrics, "--timeout", "1"});
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr("metrics " + metrics + ":"));
  r = RunCommand({RPL_CLI, "health"});
  EXPECT_EQ(r.code, 2) << r.output;
  r = RunCommand({RPL_CLI, "health", "--metrics", "no-port"});
  EXPECT_EQ(r.code, 2) << r.output;
  fs::remove_all(dir);
  fs::remove(dds);
}

TEST(DeployTlsTest, ComposeServicesRunMutualTlsWithTheFilesOfTheInitService) {
  const LocalPki pki = MakeLocalPki();
  ASSERT_EQ(pki.run.code, 0) << pki.run.output;
  // Run again (a restarted compose fleet): the CA and the key are kept.
  const std::string ca_pem = ReadFile((pki.root / "pki/ca.crt").string());
  const Result again = MakeLocalPki(/*fresh=*/false).run;
  ASSERT_EQ(again.code, 0) << again.output;
  EXPECT_THAT(again.output, HasSubstr("keeping the CA"));
  EXPECT_THAT(again.output, HasSubstr("keeping the policy signing key"));
  EXPECT_EQ(ReadFile((pki.root / "pki/ca.crt").string()), ca_pem);
  EXPECT_FALSE(pki.fleet.empty());
  ASSERT_FALSE(pki.actor_ids.empty());

  const YAML::Node services = ComposeServices();
  const std::map<std::string, std::string> configs = ComposeServiceConfigs();
  std::set<std::string> actor_hosts;
  for (const auto& [name, file] : configs) {
    SCOPED_TRACE(name);
    const YAML::Node config = ServiceConfig(file);
    // TLS on, deliberately: ca, cert and key; never insecure.
    ASSERT_TRUE(config["tls"]) << file << " has no tls section";
    EXPECT_FALSE(config["tls"]["insecure"]);
    for (const char* k : {"ca", "cert", "key"}) EXPECT_TRUE(config["tls"][k]) << k;
    // Every file it names is on a read-only mount of a volume the init service writes, and is
    // there once the init service ran.
    for (const auto& [key, path] : PkiPathsOf(config)) {
      bool read_only = false;
      const std::string local = pki.Local(name, path, &read_only);
      ASSERT_FALSE(local.empty()) << key << " " << path << " is on no volume of " << pki.service;
      EXPECT_TRUE(read_only) << key << " " << path;
      EXPECT_TRUE(fs::exists(local))
          << key << " " << path << ": " << pki.service << " does not write it";
    }
    // The health check's TLS files too.
    const std::vector<std::string> health = Strings(Merged(services[name])["healthcheck"]["test"]);
    if (!FlagValue(health, "--grpc").empty()) {
      for (const char* flag : {"--tls-ca", "--tls-cert", "--tls-key"}) {
        const std::string local = pki.Local(name, FlagValue(health, flag));
        EXPECT_TRUE(!local.empty() && fs::exists(local)) << flag << " " << FlagValue(health, flag);
      }
    }
    if (IsActorService(name)) {
      const std::string host = Merged(services[name])["hostname"].as<std::string>();
      actor_hosts.insert(host);
      EXPECT_NE(std::find(pki.actor_ids.begin(), pki.actor_ids.end(), host), pki.actor_ids.end())
          << "no certificate is issued for actor " << host;
      EXPECT_FALSE(config["policy_public_keys"].IsNull());
    }
  }
  EXPECT_EQ(actor_hosts, std::set<std::string>(pki.actor_ids.begin(), pki.actor_ids.end()));
  EXPECT_EQ(ServiceConfig("learner.yaml")["fleet"].as<std::string>(), pki.fleet);
  // The CA key is on the init service's volume only; the signing key on the learner's only; an
  // actor sees its own pair and no other key.
  for (const auto& kv : services) {
    const std::string name = kv.first.as<std::string>();
    for (const Mount& m : Mounts(kv.second)) {
      if (!pki.volumes.count(m.source) || name == pki.service) continue;
      const fs::path dir = pki.volumes.at(m.source);
      EXPECT_FALSE(fs::exists(dir / "ca.key")) << name << " mounts the CA key (" << m.source << ")";
      if (name != "rpl-learner") {
        EXPECT_FALSE(fs::exists(dir / "policy_signing_key.pem"))
            << name << " mounts the signing key";
      }
      if (IsActorService(name)) {
        for (const auto& e : fs::directory_iterator(dir)) {
          const std::string f = e.path().filename().string();
          EXPECT_TRUE(f == "ca.crt" || f == "actor.crt" || f == "actor.key" ||
                      f == "policy_signing_key.pub.pem")
              << name << " sees " << f;
        }
      }
    }
  }

  // The files serve. rpl-replay with its config (addresses, DDS and state moved to this test):
  // healthy over mutual TLS to its health check's certificate and to the learner's client pair,
  // refused in plaintext.
  const std::string dds = testing_dds::UseLoopbackDdsConfig("rpl_deploy_tls_dds");
  const std::string replay_config_path =
      LocalConfig(pki, "rpl-replay", ReadFile((kDeploy / "compose/replay.yaml").string()));
  ASSERT_FALSE(replay_config_path.empty());
  YAML::Node replay_config = YAML::LoadFile(replay_config_path);
  replay_config["listen_address"] = "127.0.0.1:0";
  replay_config["metrics_address"] = "127.0.0.1:0";
  replay_config["dds"]["domain_id"] = testing_dds::DomainIdForCurrentTest("tls");
  replay_config["dds"]["topic"] = "deploy_tls";
  replay_config["durability"]["dir"] = (pki.root / "replay/data").string();
  replay_config["checkpoint"]["path"] = (pki.root / "replay/table.ckpt").string();
  {
    YAML::Emitter e;
    e << replay_config;
    std::ofstream(replay_config_path) << e.c_str() << "\n";
  }
  Child replay;
  ASSERT_TRUE(replay.Spawn({RPL_REPLAY, "--config", replay_config_path},
                           (pki.root / "replay.err").string()));
  const std::string replay_address = replay.WaitForLine("listening on ", absl::Seconds(30));
  ASSERT_FALSE(replay_address.empty()) << ReadFile((pki.root / "replay.err").string());
  const std::vector<std::string> health =
      Strings(Merged(services["rpl-replay"])["healthcheck"]["test"]);
  const YAML::Node learner_config = ServiceConfig("learner.yaml");
  const std::string learner_cert =
      pki.Local("rpl-learner", learner_config["tls"]["client_cert"].as<std::string>());
  const std::string learner_key =
      pki.Local("rpl-learner", learner_config["tls"]["client_key"].as<std::string>());
  const std::string ca = pki.Local("rpl-replay", FlagValue(health, "--tls-ca"));
  Result r = RunCommand({RPL_CLI, "health", "--timeout", "10", "--grpc", replay_address, "--tls-ca",
                         ca, "--tls-cert", pki.Local("rpl-replay", FlagValue(health, "--tls-cert")),
                         "--tls-key", pki.Local("rpl-replay", FlagValue(health, "--tls-key"))});
  EXPECT_EQ(r.code, 0) << r.output;
  r = RunCommand({RPL_CLI, "health", "--timeout", "10", "--grpc", replay_address, "--tls-ca", ca,
                  "--tls-cert", learner_cert, "--tls-key", learner_key});
  EXPECT_EQ(r.code, 0) << r.output;
  r = RunCommand({RPL_CLI, "health", "--grpc", replay_address, "--timeout", "2"});
  EXPECT_EQ(r.code, 1) << r.output;

  // rpl-learner with its config (addresses and out_dir moved to this test): it samples the
  // replay service over mutual TLS with its client pair and serves version 1, signed with its
  // key, on its PolicyService. Each actor's files fetch its own vehicles' version, verified
  // with the actor's trusted key, and are refused another actor's vehicles.
  const std::string learner_config_path =
      LocalConfig(pki, "rpl-learner", ReadFile((kDeploy / "compose/learner.yaml").string()));
  ASSERT_FALSE(learner_config_path.empty());
  {
    YAML::Node c = YAML::LoadFile(learner_config_path);
    c["replay_address"] = replay_address;
    c["listen_address"] = "127.0.0.1:0";
    c["metrics_address"] = "127.0.0.1:0";
    c["out_dir"] = (pki.root / "learner").string();
    YAML::Emitter e;
    e << c;
    std::ofstream(learner_config_path) << e.c_str() << "\n";
  }
  Child learner;
  ASSERT_TRUE(learner.Spawn({RPL_LEARNER, "--config", learner_config_path},
                            (pki.root / "learner.err").string()));
  const std::string policy_address = learner.WaitForLine("listening on ", absl::Seconds(60));
  ASSERT_FALSE(policy_address.empty()) << ReadFile((pki.root / "learner.err").string());
  EXPECT_THAT(ReadFile((pki.root / "learner.err").string()),
              HasSubstr("signing published versions with key"));
  const YAML::Node actor_config = ServiceConfig("actor.yaml");
  for (const auto& [name, file] : configs) {
    if (!IsActorService(name)) continue;
    SCOPED_TRACE(name);
    auto actor_file = [&](const char* key) {
      return pki.Local(name, actor_config["tls"][key].as<std::string>());
    };
    const std::vector<std::string> fetch = {
        RPL_CLI,        "fetch-policy",
        "--server",     policy_address,
        "--out",        (pki.root / (name + ".rplw")).string(),
        "--tls-ca",     actor_file("ca"),
        "--tls-cert",   actor_file("cert"),
        "--tls-key",    actor_file("key"),
        "--public-key", pki.Local(name, Strings(actor_config["policy_public_keys"])[0]),
        "--timeout",    "10",
        "--vehicle"};
    const std::string host = Merged(services[name])["hostname"].as<std::string>();
    std::vector<std::string> own = fetch;
    own.push_back(host + "-v0");
    r = RunCommand(own);
    EXPECT_EQ(r.code, 0) << r.output;
    EXPECT_THAT(r.output, HasSubstr("signature verified"));
    std::vector<std::string> other = fetch;
    other.push_back(host == pki.actor_ids[0] ? pki.actor_ids.back() + "-v0"
                                             : pki.actor_ids[0] + "-v0");
    r = RunCommand(other);
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_THAT(r.output, HasSubstr("is not covered by the client certificate"));
  }

  // One rpl-actor with its config (the first actor service's files; addresses and DDS moved
  // to this test): it applies the learner's signed version over mutual TLS.
  const std::string first_actor = pki.actor_ids[0];
  const std::string actor_config_path =
      LocalConfig(pki, first_actor, ReadFile((kDeploy / "compose/actor.yaml").string()));
  ASSERT_FALSE(actor_config_path.empty());
  {
    YAML::Node c = YAML::LoadFile(actor_config_path);
    c["policy_address"] = policy_address;
    c["metrics_address"] = "127.0.0.1:0";
    c["vehicles"] = 1;
    c["dds"]["domain_id"] = replay_config["dds"]["domain_id"];
    c["dds"]["topic"] = "deploy_tls";
    c["dds"]["telemetry_topic"] = "deploy_tls_telemetry";
    YAML::Emitter e;
    e << c;
    std::ofstream(actor_config_path) << e.c_str() << "\n";
  }
  Child actor;
  ASSERT_TRUE(
      actor.Spawn({RPL_ACTOR, "--config", actor_config_path}, (pki.root / "actor.err").string()));
  EXPECT_TRUE(actor.WaitForExactLine("applied policy version 1", absl::Seconds(60)))
      << ReadFile((pki.root / "actor.err").string());
  actor.Signal(SIGTERM);
  EXPECT_EQ(actor.Wait(absl::Seconds(60)), 0) << ReadFile((pki.root / "actor.err").string());
  learner.Signal(SIGTERM);
  EXPECT_EQ(learner.Wait(absl::Seconds(60)), 0) << ReadFile((pki.root / "learner.err").string());
  replay.Signal(SIGTERM);
  EXPECT_EQ(replay.Wait(absl::Seconds(30)), 0) << ReadFile((pki.root / "replay.err").string());
  fs::remove(dds);
  fs::remove_all(pki.root);
}

}  // namespace
}  // namespace rpl
