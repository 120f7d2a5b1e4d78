// The actor's configuration: strict loading (unknown keys and bad values name the file, the
// line and the field), Validate(), and rpl-actor's exit codes for bad command lines and
// configs.
#include "actor/actor.h"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::actor {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr char kFullConfig[] = R"(actor_id: fleet-b
vehicles: 3
agent: rl
policy_address: 127.0.0.1:5555
metrics_address: 127.0.0.1:0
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
  };
  for (const Case& k : cases) {
    auto c = LoadActorConfig(Write(k.yaml));
    ASSERT_FALSE(c.ok()) << k.yaml;
    EXPECT_TRUE(absl::IsInvalidArgument(c.status())) << c.status();
    EXPECT_THAT(c.status().message(), HasSubstr(k.want)) << k.yaml;
  }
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

}  // namespace
}  // namespace rpl::actor
