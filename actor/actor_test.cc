// The actor's configuration: strict loading (unknown keys and bad values name the file, the
// line and the field), Validate(), and rpl-actor's exit codes for bad command lines and
// configs. RunActor in-process against a replay ingest (real Cyclone DDS on loopback):
// deterministic drives per seed, per-vehicle variation, every published step accepted, each
// vehicle's baseline MPG (rpl_vehicle_baseline_mpg) equal to its evaluation drive on the source.
#include "actor/actor.h"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"
#include "tests/dds_test_util.h"

namespace rpl::actor {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr char kFullConfig[] = R"(actor_id: fleet-b
vehicles: 3
agent: rl
policy_address: 127.0.0.1:5555
metrics_address: 127.0.0.1:0
state_dir: state/a
dds:
  domain_id: 7
  topic: exp_t
  telemetry_topic: tel_t
chunk_steps: 10
routes: [us06, hwfet]
noise: false
eval_every_episodes: 2
max_episodes: 6
realtime_factor: 1.5
seed: 42
sim:
  dt_s: 0.2
  vehicle:
    mass_kg: 12000
  fleet:
    mass_kg: [10000, 14000]
)";

class ActorConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) /
           ("rpl_actor_config_" + std::to_string(getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Write(const std::string& text) {
    const fs::path p = dir_ / "actor.yaml";
    std::ofstream(p) << text;
    return p.string();
  }

  // Runs rpl-actor with `args`; returns its exit code, its stderr in *err.
  int RunBinary(const std::vector<std::string>& args, std::string* err) {
    const std::string err_path = (dir_ / "stderr.txt").string();
    std::vector<std::string> all = {RPL_ACTOR};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t pid = fork();
    if (pid == 0) {
      const int fd = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) {
        dup2(fd, 2);
        dup2(fd, 1);
      }
      execv(argv[0], argv.data());
      _exit(127);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    std::ifstream in(err_path);
    std::stringstream s;
    s << in.rdbuf();
    *err = s.str();
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

  fs::path dir_;
};

TEST_F(ActorConfigTest, LoadsEveryKey) {
  auto c = LoadActorConfig(Write(kFullConfig));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->actor_id, "fleet-b");
  EXPECT_EQ(c->vehicles, 3);
  EXPECT_EQ(c->agent, policy::AgentKind::kRl);
  EXPECT_EQ(c->policy_address, "127.0.0.1:5555");
  EXPECT_EQ(c->metrics_address, "127.0.0.1:0");
  EXPECT_EQ(c->domain_id, 7);
  EXPECT_EQ(c->topic, "exp_t");
  EXPECT_EQ(c->telemetry_topic, "tel_t");
  EXPECT_EQ(c->chunk_steps, 10);
  EXPECT_EQ(c->routes, (std::vector<std::string>{"us06", "hwfet"}));
  EXPECT_FALSE(c->noise);
  EXPECT_EQ(c->eval_every_episodes, 2);
  EXPECT_EQ(c->max_episodes, 6);
  EXPECT_DOUBLE_EQ(c->realtime_factor, 1.5);
  EXPECT_EQ(c->seed, 42u);
  EXPECT_DOUBLE_EQ(c->sim.vehicle.mass_kg, 12000.0);
  EXPECT_EQ(c->sim.fleet.mass_kg, (std::vector<double>{10000.0, 14000.0}));
  EXPECT_EQ(c->vehicle_id(2), "fleet-b-v2");
  // Relative to the config file's directory.
  EXPECT_EQ(c->state_dir, (dir_ / "state/a").string());
}

TEST_F(ActorConfigTest, DefaultsAreValidAndAnEmptyFileLoads) {
  EXPECT_TRUE(ActorConfig{}.Validate().ok());
  auto c = LoadActorConfig(Write(""));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->actor_id, "a0");
  EXPECT_EQ(c->vehicles, 4);
  EXPECT_EQ(c->routes, (std::vector<std::string>{"ftp75+hudds"}));
  EXPECT_TRUE(c->policy_address.empty());
}

TEST_F(ActorConfigTest, ShippedConfigLoads) {
  auto c = LoadActorConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/actor.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->vehicles, 4);
  EXPECT_EQ(c->sim.fleet.mass_kg.size(), 2u);
}

TEST_F(ActorConfigTest, UnknownKeyIsRejectedNamingFileAndLine) {
  auto c = LoadActorConfig(Write("actor_id: a0\nvehicles: 2\nvehicle_count: 3\n"));
  ASSERT_FALSE(c.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(c.status())) << c.status();
  EXPECT_THAT(c.status().message(), HasSubstr("actor.yaml:3"));
  EXPECT_THAT(c.status().message(), HasSubstr("vehicle_count"));
  c = LoadActorConfig(Write("dds:\n  domain_id: 1\n  topik: x\n"));
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(c.status().message(), HasSubstr("dds.topik"));
}

TEST_F(ActorConfigTest, BadValuesNameTheField) {
  struct Case {
    std::string yaml, want;
  };
  const std::vector<Case> cases = {
      {"actor_id: a0\nvehicles: 0\n", "actor.yaml:2: vehicles: 0 has to be in 1..1024"},
      {"agent: ppo\n", "actor.yaml:1: agent: 'ppo' is neither rl nor rpl"},
      {"dds:\n  domain_id: 300\n", "actor.yaml:2: dds.domain_id: 300 is outside 0..230"},
      {"dds:\n  telemetry_topic: ''\n", "dds.telemetry_topic: is empty"},
      {"chunk_steps: 5000\n", "actor.yaml:1: chunk_steps: 5000 has to be in 1..4096"},
      {"routes: []\n", "routes: has to name at least one route"},
      {"routes: [nosuch_cycle]\n", "actor.yaml:1: routes: 'nosuch_cycle'"},
      {"eval_every_episodes: -1\n", "actor.yaml:1: eval_every_episodes: -1"},
      {"max_episodes: -2\n", "actor.yaml:1: max_episodes: -2"},
      {"realtime_factor: -1\n", "actor.yaml:1: realtime_factor: -1"},
      {"metrics_address: nowhere\n", "actor.yaml:1: metrics_address: 'nowhere' is not host:port"},
      {"policy_address: nowhere\n", "actor.yaml:1: policy_address: 'nowhere'"},
      {"actor_id: 'a b'\n", "actor.yaml:1: actor_id: 'a b' may hold only"},
      {"vehicles: many\n", "actor.yaml:1: vehicles"},
      {"sim:\n  dt_s: -1\n", "dt_s"},
      {"require_signed: true\n",
       "actor.yaml:1: require_signed: is true but policy_public_keys is empty"},
      {"require_signed: maybe\n", "actor.yaml:1: require_signed: 'maybe' is none of"},
      {"safety:\n  max_torque_nm: -70000\n", "actor.yaml:2: safety.max_torque_nm: (-70000)"},
      {"safety:\n  max_residual_torque_nm: 0\n", "actor.yaml:2: safety.max_residual_torque_nm"},
      {"safety:\n  max_policy_age_s: -1\n", "actor.yaml:2: safety.max_policy_age_s"},
      {"safety:\n  max_torque: 1\n", "safety.max_torque"},
      {"policy_public_keys: [/nonexistent/k.pem]\n",
       "actor.yaml:1: policy_public_keys: public key /nonexistent/k.pem: no such file"},
  };
  for (const Case& k : cases) {
    auto c = LoadActorConfig(Write(k.yaml));
    ASSERT_FALSE(c.ok()) << k.yaml;
    EXPECT_TRUE(absl::IsInvalidArgument(c.status())) << c.status();
    EXPECT_THAT(c.status().message(), HasSubstr(k.want)) << k.yaml;
  }
}

TEST_F(ActorConfigTest, LoadsTrustedKeysAndTheSafetyEnvelope) {
  auto key = WriteNewKeyPair((dir_ / "keys").string(), /*overwrite=*/true);
  ASSERT_TRUE(key.ok()) << key.status();
  const std::string pub = (dir_ / "keys" / kPublicKeyFileName).string();
  auto c = LoadActorConfig(Write("policy_public_keys: ['" + pub + "']\nsafety:\n" +
                                 "  max_residual_torque_nm: 1200\n  min_torque_nm: -9000\n" +
                                 "  max_torque_nm: 8000\n  max_policy_age_s: 3600\n"));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->policy_public_keys, (std::vector<std::string>{pub}));
  EXPECT_TRUE(c->requires_signed());  // auto: a key is set
  EXPECT_DOUBLE_EQ(c->safety.max_residual_torque_nm, 1200.0);
  EXPECT_DOUBLE_EQ(c->safety.min_torque_nm, -9000.0);
  EXPECT_DOUBLE_EQ(c->safety.max_torque_nm, 8000.0);
  EXPECT_DOUBLE_EQ(c->safety.max_policy_age_s, 3600.0);
  c = LoadActorConfig(Write("policy_public_keys: ['" + pub + "']\nrequire_signed: false\n"));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->requires_signed());
  c = LoadActorConfig(Write(""));
  ASSERT_TRUE(c.ok());
  EXPECT_FALSE(c->requires_signed());  // no keys: nothing to check
}

TEST_F(ActorConfigTest, ValidateNamesTheField) {
  ActorConfig c;
  c.vehicles = 2000;
  EXPECT_THAT(c.Validate().message(), HasSubstr("vehicles: 2000"));
  c = ActorConfig{};
  c.domain_id = -1;
  EXPECT_THAT(c.Validate().message(), HasSubstr("dds.domain_id: -1"));
  c = ActorConfig{};
  c.telemetry_topic = c.topic;
  EXPECT_THAT(c.Validate().message(), HasSubstr("dds.telemetry_topic"));
}

TEST_F(ActorConfigTest, BinaryExitsTwoOnBadConfigsAndCommandLines) {
  std::string err;
  EXPECT_EQ(RunBinary({"--config", Write("vehicles: 2\nbogus: 1\n")}, &err), 2);
  EXPECT_THAT(err, HasSubstr("actor.yaml:2"));
  EXPECT_THAT(err, HasSubstr("bogus"));
  EXPECT_EQ(RunBinary({"--config", Write("vehicles: -3\n")}, &err), 2);
  EXPECT_THAT(err, HasSubstr("actor.yaml:1: vehicles: -3"));
  EXPECT_EQ(RunBinary({"--config", (dir_ / "missing.yaml").string()}, &err), 2);
  EXPECT_THAT(err, HasSubstr("missing.yaml"));
  EXPECT_EQ(RunBinary({}, &err), 2);
  EXPECT_THAT(err, HasSubstr("--config"));
  EXPECT_EQ(RunBinary({"--frobnicate"}, &err), 2);
  EXPECT_THAT(err, HasSubstr("--frobnicate"));
  EXPECT_EQ(RunBinary({"--help"}, &err), 0);
  EXPECT_THAT(err, HasSubstr("usage: rpl-actor --config FILE"));
}

TEST(ActorIdFromHostNameTest, KeepsShortNamesAndShortensLongOnesDistinctly) {
  EXPECT_EQ(ActorIdFromHostName("3f2a9c1b7d4e"), "3f2a9c1b7d4e");  // a container's host name
  EXPECT_EQ(ActorIdFromHostName("rpl-actor-7d4b9c8f6-x2k9p"), "rpl-actor-7d4b9c8f6-x2k9p");
  EXPECT_EQ(ActorIdFromHostName("truck host/1"), "truck-host-1");
  EXPECT_EQ(ActorIdFromHostName(""), "actor");
  const std::string a(50, 'a'), b = std::string(49, 'a') + "b";
  const std::string ia = ActorIdFromHostName(a), ib = ActorIdFromHostName(b);
  EXPECT_EQ(ia.size(), kMaxAutoActorIdBytes);
  EXPECT_EQ(ib.size(), kMaxAutoActorIdBytes);
  EXPECT_EQ(ia.substr(0, 31), std::string(31, 'a'));
  EXPECT_NE(ia, ib);
  EXPECT_EQ(ActorIdFromHostName(a), ia);  // deterministic: reruns keep their seeds
  ActorConfig c;
  c.actor_id = ia;
  EXPECT_TRUE(c.Validate().ok());
  EXPECT_LE(c.vehicle_id(1023).size(), 64u);
}

TEST_F(ActorConfigTest, AutoActorIdIsTheHostName) {
  char host[256] = {};
  ASSERT_EQ(gethostname(host, sizeof host - 1), 0);
  auto c = LoadActorConfig(Write("actor_id: auto\n"));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->actor_id, ActorIdFromHostName(host));
  EXPECT_NE(c->actor_id, "auto");
  auto id = ResolveActorId("a7");
  ASSERT_TRUE(id.ok());
  EXPECT_EQ(*id, "a7");
}

TEST_F(ActorConfigTest, BinaryChecksConfigAndTakesAnActorIdOverride) {
  char host[256] = {};
  ASSERT_EQ(gethostname(host, sizeof host - 1), 0);
  std::string out;
  const std::string cfg = Write("actor_id: a0\nvehicles: 2\n");
  EXPECT_EQ(RunBinary({"--config", cfg, "--check-config"}, &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("config ok: actor a0: 2 vehicles"));
  EXPECT_EQ(RunBinary({"--config", cfg, "--actor-id", "truck-7", "--check-config"}, &out), 0)
      << out;
  EXPECT_THAT(out, HasSubstr("config ok: actor truck-7: 2 vehicles"));
  EXPECT_EQ(RunBinary({"--config", cfg, "--actor-id=auto", "--check-config"}, &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("config ok: actor " + ActorIdFromHostName(host) + ":"));
  EXPECT_EQ(RunBinary({"--config", cfg, "--actor-id", "bad id", "--check-config"}, &out), 2);
  EXPECT_THAT(out, HasSubstr("--actor-id: actor_id: 'bad id'"));
  EXPECT_EQ(RunBinary({"--config", Write("vehicles: 0\n"), "--check-config"}, &out), 2);
  EXPECT_THAT(out, HasSubstr("vehicles"));
  ASSERT_EQ(Write("actor_id: a0\nvehicles: 2\n"), cfg);
  EXPECT_EQ(RunBinary({"--config", cfg, "--check-config"}, &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("state dir (none: nothing kept across restarts)"));
  EXPECT_EQ(RunBinary({"--config", cfg, "--state-dir", "/var/lib/rpl/a0", "--check-config"}, &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("state dir /var/lib/rpl/a0"));
}

TEST_F(ActorConfigTest, AStateDirThatCannotBeADirectoryIsAnErrorNamingIt) {
  const fs::path file = dir_ / "not_a_dir";
  std::ofstream(file) << "x";
  ActorConfig c;
  c.state_dir = file.string();
  absl::Status s = RunActor(c, nullptr);
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition) << s;
  EXPECT_THAT(s.message(), HasSubstr("state_dir " + file.string() + ": exists and is not a directory"));
}

// RunActor in-process against a replay ingest on a per-test DDS domain (loopback).
class RunActorTest : public ActorConfigTest {
 protected:
  static void SetUpTestSuite() {
    dds_config_ = new std::string(testing_dds::UseLoopbackDdsConfig("rpl_actor_run_dds"));
  }
  static void TearDownTestSuite() {
    fs::remove(*dds_config_);
    delete dds_config_;
    dds_config_ = nullptr;
  }

  // A 26 s route: 2 s standing, up to 8 m/s, 8 s cruising, down, 2 s standing.
  std::string WriteRoute() {
    const fs::path p = dir_ / "route.csv";
    std::ofstream out(p);
    out << "time_s,speed_mps\n";
    int t = 0;
    for (double v :
         {0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 8, 8, 8, 8, 8, 8, 8, 8, 7, 6, 5, 4, 3, 2, 1, 0, 0}) {
      out << t++ << "," << v << "\n";
    }
    return p.string();
  }

  ActorConfig SmallConfig() {
    ActorConfig c;
    c.actor_id = "u0";
    c.vehicles = 3;
    c.domain_id = testing_dds::DomainIdForCurrentTest("actor_run.");
    c.routes = {WriteRoute()};
    c.eval_every_episodes = 2;
    c.max_episodes = 2;
    c.chunk_steps = 7;
    c.seed = 11;
    c.sim.fleet.mass_kg = {8000.0, 14000.0};
    c.sim.fleet.drag_coefficient = {0.6, 0.9};
    return c;
  }

  struct RunResult {
    std::vector<std::string> lines;
    int64_t published = 0;  // sum of the final lines' experience_steps
    replay::IngestCounters ingest;
  };

  // Runs `c` to its end against a fresh ingest on its own topic; `also` sees every line too
  // (on RunActor's thread, while the actor runs).
  RunResult Run(ActorConfig c, const std::function<void(const std::string&)>& also = {}) {
    RunResult r;
    c.topic = "rpl_actor_run_" + std::to_string(getpid()) + "_" + std::to_string(runs_++);
    c.telemetry_topic = c.topic + "_telemetry";
    const int obs =
        policy::ObservationSize(c.agent, *policy::ParseObservationMode(c.sim.observation));
    replay::TableOptions topt;
    topt.max_size = 10000;
    topt.spec = {4, obs + 5};
    auto table = replay::Table::Create(topt);
    EXPECT_TRUE(table.ok()) << table.status();
    if (!table.ok()) return r;
    replay::IngestOptions io;
    io.domain_id = c.domain_id;
    io.topic = c.topic;
    io.obs_size = obs;
    io.sequence_length = 4;
    auto ingest = replay::ExperienceIngest::Create(io, table->get());
    EXPECT_TRUE(ingest.ok()) << ingest.status();
    if (!ingest.ok()) return r;
    absl::Status s =
        RunActor(c, nullptr, [&](const std::string& line) {
          r.lines.push_back(line);
          if (also) also(line);
        });
    EXPECT_TRUE(s.ok()) << s;
    for (const std::string& line : r.lines) {
      if (line.rfind("final ", 0) != 0) continue;
      const size_t at = line.find(" experience_steps ");
      EXPECT_NE(at, std::string::npos) << line;
      r.published += std::stoll(line.substr(at + 18));
    }
    const absl::Time deadline = absl::Now() + absl::Seconds(10);
    while ((*ingest)->counters().steps_accepted < r.published && absl::Now() < deadline) {
      absl::SleepFor(absl::Milliseconds(10));
    }
    r.ingest = (*ingest)->counters();
    (*ingest)->Stop();
    return r;
  }

  static std::vector<std::string> Episodes(const RunResult& r) {
    std::vector<std::string> out;
    for (const std::string& line : r.lines) {
      if (line.rfind("episode ", 0) == 0) out.push_back(line);
    }
    return out;
  }

  static std::string* dds_config_;
  int runs_ = 0;
};
std::string* RunActorTest::dds_config_ = nullptr;

TEST_F(RunActorTest, SameSeedSameDrivesEachVehicleItsOwnAndEveryStepArrives) {
  const RunResult a = Run(SmallConfig());
  const RunResult b = Run(SmallConfig());
  ASSERT_EQ(Episodes(a).size(), 6u);  // 3 vehicles x (1 training + 1 evaluation drive)
  EXPECT_EQ(Episodes(a), Episodes(b));
  // Each vehicle has its own mass and drag: different fuel figures on the same route.
  std::set<std::string> mpg;
  for (const std::string& line : Episodes(a)) {
    if (line.find(" 1 eval mpg ") != std::string::npos) mpg.insert(line.substr(line.find(" mpg ")));
  }
  EXPECT_EQ(mpg.size(), 3u);
  // The source alone: policy version 0 everywhere.
  for (const std::string& line : Episodes(a)) EXPECT_THAT(line, HasSubstr("policy_version 0"));
  // Another seed, other drives.
  ActorConfig other = SmallConfig();
  other.seed = 12;
  EXPECT_NE(Episodes(Run(other)), Episodes(a));
  // Every published step arrived once; only the training drive wrote experience (its steps
  // plus the final state), so each vehicle published fewer steps than it drove.
  EXPECT_GT(a.published, 0);
  EXPECT_EQ(a.ingest.steps_accepted, a.published);
  EXPECT_EQ(a.ingest.gaps, 0);
  EXPECT_EQ(a.ingest.duplicate_steps, 0);
  EXPECT_EQ(a.ingest.chunks_rejected, 0);
  EXPECT_EQ(a.ingest.vehicles, 3);
}

TEST_F(RunActorTest, RlAgentWithoutAPolicyDrivesTheSourceAndWritesValidExperience) {
  ActorConfig c = SmallConfig();
  c.agent = policy::AgentKind::kRl;
  c.eval_every_episodes = 0;
  c.max_episodes = 1;
  const RunResult r = Run(c);
  ASSERT_EQ(Episodes(r).size(), 3u);
  EXPECT_GT(r.published, 0);
  EXPECT_EQ(r.ingest.steps_accepted, r.published);
  EXPECT_EQ(r.ingest.chunks_rejected, 0);
  EXPECT_EQ(r.ingest.gaps, 0);
}

// The baseline: the source policy alone on each vehicle's route, no noise, simulated at
// start-up. With no policy and every episode an evaluation drive (no noise), each vehicle's
// drive is that very simulation, so its MPG equals the baseline; the gauge serves it.
TEST_F(RunActorTest, BaselineMpgIsTheSourceAloneOnTheVehiclesRouteAndIsExported) {
  ActorConfig c = SmallConfig();
  c.eval_every_episodes = 1;
  c.max_episodes = 1;
  std::map<std::string, double> exported;
  std::string scrape_error;
  const RunResult r = Run(c, [&](const std::string& line) {
    if (line.rfind("metrics on ", 0) != 0) return;
    absl::StatusOr<std::string> body = HttpGet(line.substr(11), "/metrics");
    if (!body.ok()) {
      scrape_error = std::string(body.status().message());
      return;
    }
    for (const MetricSample& s : ParseMetrics(*body)) {
      if (s.name == "rpl_vehicle_baseline_mpg") exported[s.labels.at("vehicle")] = s.value;
    }
  });
  EXPECT_EQ(scrape_error, "");
  std::map<std::string, std::string> baseline, eval;  // vehicle -> printed MPG
  for (const std::string& line : r.lines) {
    std::vector<std::string> w = absl::StrSplit(line, ' ');
    // "baseline VEHICLE mpg M", "episode VEHICLE 0 eval mpg M ..."
    if (w.size() == 4 && w[0] == "baseline" && w[2] == "mpg") baseline[w[1]] = w[3];
    if (w.size() >= 6 && w[0] == "episode" && w[3] == "eval" && w[4] == "mpg") eval[w[1]] = w[5];
  }
  ASSERT_EQ(baseline.size(), 3u);
  EXPECT_EQ(eval, baseline);
  ASSERT_EQ(exported.size(), 3u);
  std::set<std::string> distinct;
  for (const auto& [v, mpg] : baseline) {
    ASSERT_TRUE(exported.count(v)) << v;
    EXPECT_NEAR(exported[v], std::stod(mpg), 1e-5) << v;
    EXPECT_GT(exported[v], 1.0) << v;
    EXPECT_LT(exported[v], 30.0) << v;
    distinct.insert(mpg);
  }
  EXPECT_EQ(distinct.size(), 3u) << "each vehicle has its own mass and drag";
}

}  // namespace
}  // namespace rpl::actor
