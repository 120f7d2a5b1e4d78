// The `rpl` binary as a user runs it: exit codes, JSON output, error messages, trace files.
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "actor/policy_client.h"
#include "common/csv.h"
#include "common/signing.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "learner/agent_eval.h"
#include "learner/policy_store.h"
#include "nlohmann/json.hpp"
#include "policy/weights.h"

namespace {

using ::testing::HasSubstr;

struct Result {
  int exit_code;
  std::string out;  // stdout and stderr together
};

Result Rpl(const std::string& args) {
  std::string cmd = std::string(RPL_CLI) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

std::string TempPath(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto dir = std::filesystem::path(::testing::TempDir()) / (std::string("cli_") + info->name());
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

TEST(CliTest, EvalPrintsATable2RowAsJson) {
  Result r = Rpl("eval --policy baseline --cycle ftp75+hudds --runs 3 --noise --seed 5 --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  for (const char* key :
       {"cycle", "policy", "runs", "mpg_mean", "mpg_std", "accel_rmse", "shifts_mean",
        "travel_time_s_mean", "distance_km_mean", "fuel_kg_mean"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["cycle"], "ftp75+hudds");
  EXPECT_EQ(j["runs"], 3);
  EXPECT_GT(j["mpg_mean"].get<double>(), 5.0);
  EXPECT_LT(j["mpg_mean"].get<double>(), 10.0);
  // Same seed, same numbers.
  Result again = Rpl("eval --policy baseline --cycle ftp75+hudds --runs 3 --noise --seed 5 --json");
  EXPECT_EQ(again.out, r.out);
}

TEST(CliTest, EvalTakesACycleCsvPathAndWritesATrace) {
  std::string cycle = TempPath("ramp.csv");
  {
    std::ofstream f(cycle);
    f << "time_s,speed_mps\n";
    for (int t = 0; t <= 120; ++t)
      f << t << "," << (t < 100 ? std::min(t * 0.3, 15.0) : std::max(0.0, 15.0 - (t - 100)))
        << "\n";
  }
  std::string trace = TempPath("trace.csv");
  Result r = Rpl("eval --cycle " + cycle + " --runs 1 --trace " + trace + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto t = rpl::ReadNumericCsv(
      trace,
      {"time_s", "lead_speed_mps", "ego_speed_mps", "gap_m", "a_des_mps2", "a_e_mps2", "gear",
       "engine_rpm", "engine_torque_nm", "wheel_torque_nm", "brake_torque_nm", "fuel_rate_g_per_s",
       "reward", "term_accel", "term_torque", "term_fuel", "term_gear", "term_power_reserve"});
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_GE(t->rows.size(), 600u);  // 120 s at 0.2 s
  EXPECT_NEAR(t->rows[0][0], 0.2, 1e-9);
  double max_speed = 0;
  for (const auto& row : t->rows) max_speed = std::max(max_speed, row[2]);
  EXPECT_GT(max_speed, 10.0);
}

TEST(CliTest, MalformedCycleIsAnErrorNamingFileAndLine) {
  std::string cycle = TempPath("bad.csv");
  std::ofstream(cycle) << "time_s,speed_mps\n0,0\n1,1\n2,oops\n";
  Result r = Rpl("eval --cycle " + cycle + " --json");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr(cycle + ":4: column 'speed_mps' value 'oops'"));
}

TEST(CliTest, UnknownCycleIsAnError) {
  Result r = Rpl("eval --cycle nonesuch");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("unknown cycle 'nonesuch'"));
}

TEST(CliTest, ConfigWithUnknownKeyIsAnErrorNamingTheLine) {
  std::string cfg = TempPath("c.yaml");
  std::ofstream(cfg) << "vehicle:\n  mass_kg: 9000\n  wings: 2\n";
  Result r = Rpl("eval --config " + cfg);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr(cfg + ":3: unknown key 'vehicle.wings'"));
}

TEST(CliTest, BrokenEngineMapIsAnErrorNamingTheFile) {
  std::string map = TempPath("map.csv");
  std::ofstream(map) << "rpm,torque_nm,fuel_g_per_s\n700,1,0.1\n";
  std::string cfg = TempPath("c.yaml");
  std::ofstream(cfg) << "engine:\n  fuel_map: " << map << "\n";
  Result r = Rpl("eval --config " + cfg);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr(map));
}

TEST(CliTest, ShippedConfigRuns) {
  Result r = Rpl(std::string("eval --runs 1 --json --config ") + RPL_SOURCE_DIR +
                 "/deploy/config/sim.yaml");
  ASSERT_EQ(r.exit_code, 0) << r.out;
}

TEST(CliTest, BenchSimReportsStepsPerSecond) {
  Result r = Rpl("bench sim --json --min-time 0.05");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["results"].size(), 2u);
  EXPECT_EQ(j["results"][0]["vehicles"], 1);
  EXPECT_EQ(j["results"][1]["vehicles"], 1024);
  EXPECT_GT(j["results"][1]["steps_per_s"].get<double>(), 1e5);
}

constexpr char kTinyLearnerBench[] =
    "bench learner --json --batch-transitions 60 --samples 4 --hidden 16,16,16 --min-time 0.01";

TEST(CliTest, BenchLearnerReportsUpdatesPerSecond) {
  Result r = Rpl(std::string(kTinyLearnerBench) + " --no-pytorch");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["benchmark"], "learner");
  EXPECT_GT(j["updates_per_s"].get<double>(), 0);
  EXPECT_GT(j["estep_critic_forward_ms"].get<double>(), 0);
  EXPECT_EQ(j["shapes"]["num_sequences"], 4);
  EXPECT_EQ(j["shapes"]["hidden_sizes"], nlohmann::json({16, 16, 16}));
  EXPECT_EQ(j["pytorch"]["status"], "skipped");
}

TEST(CliTest, BenchLearnerWithoutPythonReportsOursAndFailsOnlyWhenRequired) {
  const std::string args = std::string(kTinyLearnerBench) + " --python /nonexistent/python3";
  Result r = Rpl(args);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_THAT(r.out, HasSubstr("/nonexistent/python3 not found"));
  EXPECT_THAT(r.out, HasSubstr("\"updates_per_s\""));
  r = Rpl(args + " --require-pytorch");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("--require-pytorch"));
}

TEST(CliTest, UnknownPolicyIsAnError) {
  Result r = Rpl("eval --policy /nonexistent/weights.bin");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.out, HasSubstr("--policy"));
}

// A small RPL policy file, as `rpl train` writes one (on the default sim config's state unless
// told otherwise).
std::string WriteSmallPolicy(
    const std::string& path,
    rpl::policy::ObservationMode mode = rpl::policy::ObservationMode::kEcoAssist) {
  rpl::learner::AgentPolicy p;
  p.kind = rpl::policy::AgentKind::kRpl;
  p.actor = *rpl::policy::Mlp::Create(
      {rpl::policy::ObservationSize(p.kind, mode), 8, rpl::policy::kHeadSize}, {.seed = 3});
  EXPECT_TRUE(rpl::policy::SaveWeights(path, rpl::learner::PolicyToWeights(p, 42)).ok());
  return path;
}

// Starts `rpl ARGS...` with its stdout on a pipe; the caller reads `out`, then waits for `pid`.
struct RplProcess {
  pid_t pid = -1;
  FILE* out = nullptr;
};
RplProcess StartRpl(const std::vector<std::string>& args) {
  // argv is built before fork: the child only calls async-signal-safe functions.
  std::vector<char*> argv = {const_cast<char*>(RPL_CLI)};
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  int fds[2];
  if (pipe(fds) != 0) return {};
  pid_t pid = fork();
  if (pid < 0) return {};
  if (pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    close(fds[0]);
    close(fds[1]);
    execv(RPL_CLI, argv.data());
    _exit(127);
  }
  close(fds[1]);
  return {pid, fdopen(fds[0], "r")};
}

TEST(CliTest, ServePolicyThenFetchPolicyGivesAFileThatEvalReads) {
  const std::string policy = WriteSmallPolicy(TempPath("policy.rplw"));
  RplProcess proc =
      StartRpl({"serve-policy", "--policy", policy, "--listen", "127.0.0.1:0", "--json"});
  ASSERT_GE(proc.pid, 0);
  ASSERT_NE(proc.out, nullptr);
  const pid_t pid = proc.pid;
  FILE* server_out = proc.out;
  char line[4096] = {0};
  const bool got_line = fgets(line, sizeof line, server_out) != nullptr;
  if (!got_line) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    FAIL() << "serve-policy printed nothing";
  }
  auto started = nlohmann::json::parse(line);
  const std::string address = started["address"];
  EXPECT_EQ(started["version"], 1);
  EXPECT_EQ(address.rfind("127.0.0.1:", 0), 0u) << address;

  const std::string fetched = TempPath("fetched.rplw");
  Result r =
      Rpl("fetch-policy --server " + address + " --vehicle truck-7 --out " + fetched + " --json");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  if (r.exit_code == 0) {
    auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["version"], 1);
    EXPECT_EQ(j["sha256"], started["sha256"]);
    EXPECT_EQ(j["agent"], "rpl");
  }

  std::string cycle = TempPath("short.csv");
  {
    std::ofstream f(cycle);
    f << "time_s,speed_mps\n";
    for (int t = 0; t <= 60; ++t) f << t << "," << (t < 50 ? std::min(t * 0.3, 10.0) : 0.0) << "\n";
  }
  Result e = Rpl("eval --policy " + fetched + " --cycle " + cycle + " --runs 1 --json");
  EXPECT_EQ(e.exit_code, 0) << e.out;
  EXPECT_THAT(e.out, HasSubstr("\"policy\":\"rpl\""));

  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  fclose(server_out);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
}

TEST(CliTest, FetchPolicyWithNoServerIsAnErrorNamingTheCall) {
  // Port 1 on loopback: nothing listens there.
  Result r =
      Rpl("fetch-policy --server 127.0.0.1:1 --vehicle t --timeout 2 --out " + TempPath("x.rplw"));
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_THAT(r.out, HasSubstr("GetLatestPolicy"));
}

// A training config small enough for a test (as learner/train_test.cc's Tiny()).
std::string WriteTinyTrainConfig(const std::string& path, int cycles) {
  std::ofstream f(path);
  f << "agent: rpl\ntrain_cycle: artemis_urban\neval_cycle: artemis_urban\ncycles: " << cycles
    << "\nlearn_every_steps: 250\nbatch_transitions: 60\nmin_replay_sequences: 10\n"
       "checkpoint_every: 1\nfinal_eval_runs: 1\nfinal_eval_cycles: [artemis_urban]\n"
       "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 5\nmpo:\n  hidden_sizes: [16]\n  "
       "num_samples: 4\n";
  return path;
}

TEST(CliTest, TrainServeLetsAVehicleWatchVersionsAdvance) {
  const std::string config = WriteTinyTrainConfig(TempPath("tiny.yaml"), 4);
  const std::string out_dir = TempPath("run");
  std::filesystem::remove_all(out_dir);
  RplProcess proc = StartRpl({"train", "--config", config, "--out", out_dir, "--publish-every", "1",
                              "--serve", "127.0.0.1:0"});
  ASSERT_GE(proc.pid, 0);
  ASSERT_NE(proc.out, nullptr);
  const pid_t pid = proc.pid;
  FILE* train_out = proc.out;
  char line[4096] = {0};
  const bool got_line = fgets(line, sizeof line, train_out) != nullptr;
  const std::string first(line);
  const std::string prefix = "policy service listening on ";
  if (!got_line || first.rfind(prefix, 0) != 0) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    fclose(train_out);
    FAIL() << "rpl train --serve printed '" << first << "'";
  }
  const std::string address = first.substr(prefix.size(), first.find('\n') - prefix.size());
  EXPECT_EQ(address.rfind("127.0.0.1:", 0), 0u) << address;

  // The vehicle polls while the run trains: the version number appears, then advances.
  auto client = rpl::actor::PolicyClient::Create(
      {.server_address = address, .vehicle_id = "truck-9", .rpc_timeout = absl::Seconds(2)});
  ASSERT_TRUE(client.ok()) << client.status();
  uint64_t first_version = 0, later_version = 0;
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(15);
  while (later_version == 0 && std::chrono::steady_clock::now() < give_up) {
    auto u = (*client)->CheckForUpdate(first_version);
    if (!u.ok()) break;  // the run ended
    if (*u > 0 && first_version == 0) {
      first_version = *u;
    } else if (*u > first_version) {
      later_version = *u;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_GE(first_version, 1u);
  EXPECT_GT(later_version, first_version);
  if (later_version > 0) {
    const std::string fetched = TempPath("fetched.rplw");
    Result r =
        Rpl("fetch-policy --server " + address + " --vehicle truck-9 --out " + fetched + " --json");
    // The run may end between the check and the fetch; then the server is gone.
    if (r.exit_code == 0) {
      auto j = nlohmann::json::parse(r.out);
      EXPECT_GE(j["version"].get<uint64_t>(), later_version);
      EXPECT_EQ(j["agent"], "rpl");
    }
  }

  // Let the run finish: exit 0, every version on disk.
  std::string rest;
  while (fgets(line, sizeof line, train_out) != nullptr) rest += line;
  int status = 0;
  waitpid(pid, &status, 0);
  fclose(train_out);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status << "\n" << rest;
  EXPECT_THAT(rest, HasSubstr("cycle    4"));
  EXPECT_TRUE(std::filesystem::exists(out_dir + "/policy_versions/policy_v00000001.rplw"));
}

// A short route for evaluations: 50 s accelerating to 10 m/s and cruising, 10 s standing.
std::string WriteShortCycle(const std::string& path) {
  std::ofstream f(path);
  f << "time_s,speed_mps\n";
  for (int t = 0; t <= 60; ++t) f << t << "," << (t < 50 ? std::min(t * 0.3, 10.0) : 0.0) << "\n";
  return path;
}

// rpl train on the eco_assist state writes a 9-input policy; rpl eval reads it on the same sim
// config, and refuses it on a paper one, naming the file and both states.
TEST(CliTest, TrainThenEvalRoundTripsTheEcoAssistState) {
  const std::string config = WriteTinyTrainConfig(TempPath("eco.yaml"), 1);
  std::ofstream(config, std::ios::app) << "sim:\n  observation: eco_assist\n";
  const std::string sim = TempPath("eco_sim.yaml");
  std::ofstream(sim) << "observation: eco_assist\n";
  const std::string out_dir = TempPath("eco_run");
  std::filesystem::remove_all(out_dir);
  Result t = Rpl("train --config " + config + " --out " + out_dir);
  ASSERT_EQ(t.exit_code, 0) << t.out;
  auto policy = rpl::learner::LoadAgentPolicy(out_dir + "/policy.rplw");
  ASSERT_TRUE(policy.ok()) << policy.status();
  EXPECT_EQ(policy->actor.input_size(), 9);
  EXPECT_EQ(policy->observation(), rpl::policy::ObservationMode::kEcoAssist);

  const std::string cycle = WriteShortCycle(TempPath("eco_short.csv"));
  Result e = Rpl("eval --policy " + out_dir + " --config " + sim + " --cycle " + cycle +
                 " --runs 1 --json");
  EXPECT_EQ(e.exit_code, 0) << e.out;
  EXPECT_THAT(e.out, HasSubstr("\"policy\":\"rpl\""));
  // Without --config: the policy's own state.
  Result d = Rpl("eval --policy " + out_dir + " --cycle " + cycle + " --runs 1 --json");
  EXPECT_EQ(d.exit_code, 0) << d.out;
  // Sampled actions, as the training drives act: the same draws for the same seed, other
  // actions than the mode's; a built-in rule has nothing to draw from.
  const std::string sampled = "eval --policy " + out_dir + " --cycle " + cycle +
                              " --runs 2 --noise --seed 5 --json --sample";
  Result s1 = Rpl(sampled), s2 = Rpl(sampled);
  Result mode =
      Rpl("eval --policy " + out_dir + " --cycle " + cycle + " --runs 2 --noise --seed 5 --json");
  ASSERT_EQ(s1.exit_code, 0) << s1.out;
  EXPECT_EQ(s1.out, s2.out);
  EXPECT_THAT(s1.out, HasSubstr("\"sampled\":true"));
  EXPECT_THAT(mode.out, HasSubstr("\"sampled\":false"));
  auto reward = [](const std::string& out) {
    const size_t at = out.find("\"mean_reward\":");
    return at == std::string::npos ? 0.0 : std::stod(out.substr(at + 14));
  };
  EXPECT_NE(reward(s1.out), reward(mode.out));
  Result rule = Rpl("eval --policy glide --cycle " + cycle + " --sample");
  EXPECT_EQ(rule.exit_code, 2) << rule.out;
  EXPECT_THAT(rule.out, HasSubstr("--sample: glide is a built-in rule"));

  const std::string paper = TempPath("paper_sim.yaml");
  std::ofstream(paper) << "observation: paper\n";
  Result m =
      Rpl("eval --policy " + out_dir + " --config " + paper + " --cycle " + cycle + " --runs 1");
  EXPECT_EQ(m.exit_code, 2) << m.out;
  EXPECT_THAT(m.out, HasSubstr(out_dir +
                               "/policy.rplw: the policy reads the eco_assist state "
                               "(9 inputs), the sim config's observation is paper (6 inputs) "
                               "(--config " +
                               paper +
                               "): evaluate it with a sim config whose "
                               "observation is eco_assist"));
}

// A policy file of the paper's state (as every file before eco_assist): without --config it
// is evaluated on its own state; a --config of the eco_assist state is an error naming the
// file and both states; a paper one runs it.
TEST(CliTest, APaperPolicyOnAnEcoAssistConfigIsAnErrorNamingBothStates) {
  const std::string policy =
      WriteSmallPolicy(TempPath("paper_policy.rplw"), rpl::policy::ObservationMode::kPaper);
  const std::string cycle = WriteShortCycle(TempPath("paper_short.csv"));
  Result own = Rpl("eval --policy " + policy + " --cycle " + cycle + " --runs 1 --json");
  EXPECT_EQ(own.exit_code, 0) << own.out;
  EXPECT_THAT(own.out, HasSubstr("\"policy\":\"rpl\""));

  const std::string eco = TempPath("eco_only.yaml");
  std::ofstream(eco) << "dt_s: 0.2\n";  // observation: the default, eco_assist
  Result r =
      Rpl("eval --policy " + policy + " --config " + eco + " --cycle " + cycle + " --runs 1");
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_THAT(r.out,
              HasSubstr(policy +
                        ": the policy reads the paper state (6 inputs), the sim "
                        "config's observation is eco_assist (9 inputs) (--config " +
                        eco + "): evaluate it with a sim config whose observation is paper"));

  const std::string paper = TempPath("paper_only.yaml");
  std::ofstream(paper) << "observation: paper\n";
  Result ok = Rpl("eval --policy " + policy + " --config " + paper + " --cycle " + cycle +
                  " --runs 1 --json");
  EXPECT_EQ(ok.exit_code, 0) << ok.out;
  EXPECT_EQ(nlohmann::json::parse(ok.out)["mpg_mean"], nlohmann::json::parse(own.out)["mpg_mean"]);
}

TEST(CliTest, TrainStopsCleanlyOnSigterm) {
  const std::string config = WriteTinyTrainConfig(TempPath("tiny.yaml"), 50);
  const std::string out_dir = TempPath("run");
  std::filesystem::remove_all(out_dir);
  RplProcess proc = StartRpl({"train", "--config", config, "--out", out_dir, "--publish-every", "2",
                              "--serve", "127.0.0.1:0"});
  ASSERT_GE(proc.pid, 0);
  ASSERT_NE(proc.out, nullptr);
  const pid_t pid = proc.pid;
  FILE* train_out = proc.out;
  char line[4096] = {0};
  // The address line, then the first cycle's row.
  bool ok = fgets(line, sizeof line, train_out) != nullptr;
  ok = ok && fgets(line, sizeof line, train_out) != nullptr;
  kill(pid, SIGTERM);
  std::string rest;
  while (fgets(line, sizeof line, train_out) != nullptr) rest += line;
  int status = 0;
  waitpid(pid, &status, 0);
  fclose(train_out);
  EXPECT_TRUE(ok);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  // Stopped long before cycle 50, with the checkpoint of the cycle it finished.
  EXPECT_TRUE(std::filesystem::exists(out_dir + "/checkpoint/trainer_state.txt"));
  EXPECT_FALSE(std::filesystem::exists(out_dir + "/table2.md"));
}

TEST(CliTest, TrainServeWithoutPublishingIsAnError) {
  Result r = Rpl("train --config " + WriteTinyTrainConfig(TempPath("tiny.yaml"), 1) + " --out " +
                 TempPath("run") + " --serve 127.0.0.1:0");
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_THAT(r.out, HasSubstr("--serve needs publishing"));
}

}  // namespace

namespace rpl {
namespace {

bool IsPng(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[8] = {0};
  in.read(magic, 8);
  return in && std::string(magic, 8) == std::string("\x89PNG\r\n\x1a\n", 8) &&
         std::filesystem::file_size(path) > 10000;
}

TEST(CliTest, ReportDrawsFigures3And4AndTable2FromTrainingRuns) {
  // Two committed runs (RPL and RL), copied so that the report lands in the test's folder.
  const std::filesystem::path runs = TempPath("runs");
  std::filesystem::create_directories(runs);
  for (const char* run : {"rpl_small", "rl_small"}) {
    std::filesystem::copy(std::filesystem::path(RPL_SOURCE_DIR) / "docs/results/runs" / run,
                          runs / run,
                          std::filesystem::copy_options::recursive |
                              std::filesystem::copy_options::overwrite_existing);
  }
  Result r = Rpl("report " + runs.string() + " --cycle ftp75 --window-start 100 --window 100");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::filesystem::path out = runs / "report";
  EXPECT_TRUE(IsPng((out / "figure3.png").string()));
  EXPECT_TRUE(IsPng((out / "figure4.png").string()));
  std::ifstream t(out / "table2.md");
  std::stringstream table;
  table << t.rdbuf();
  EXPECT_THAT(table.str(), HasSubstr("| ftp75+hudds | baseline | 25 | 8.485 ± 0.063 | +0.00 % |"));
  EXPECT_THAT(table.str(), HasSubstr("rpl (selected, cycle 47) — rpl_small"));
  EXPECT_THAT(table.str(), HasSubstr("rl (final, cycle 100) — rl_small"));
  // Figure 4's traces: the baseline and both runs' selected policies on the same drive.
  for (const char* f : {"baseline.csv", "run0.csv", "run1.csv"}) {
    EXPECT_TRUE(std::filesystem::file_size(out / "traces" / f) > 1000) << f;
  }
}

TEST(CliTest, ReportOnAFolderWithoutRunsIsAClearError) {
  const std::string empty = TempPath("empty");
  std::filesystem::create_directories(empty);
  Result r = Rpl("report " + empty);
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_THAT(r.out, HasSubstr("no training output (curve.csv)"));
}

TEST(CliTest, KeygenThenRollbackAndListASignedStore) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(TempPath("x")).parent_path();
  fs::remove_all(dir / "keys");
  fs::remove_all(dir / "store");
  Result k = Rpl("keygen --out " + (dir / "keys").string() + " --json");
  ASSERT_EQ(k.exit_code, 0) << k.out;
  const auto kj = nlohmann::json::parse(k.out);
  const std::string key_path = kj["private_key"];
  struct stat st {};
  ASSERT_EQ(::stat(key_path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600);
  EXPECT_TRUE(fs::exists(dir / "keys" / rpl::kPublicKeyFileName));
  // A second keygen does not replace the key.
  Result again = Rpl("keygen --out " + (dir / "keys").string());
  EXPECT_NE(again.exit_code, 0);
  EXPECT_THAT(again.out, HasSubstr("already exists"));

  // A learner's store: two signed versions.
  auto key = rpl::SigningKey::Load(key_path);
  ASSERT_TRUE(key.ok()) << key.status();
  EXPECT_EQ(key->key_id(), kj["key_id"]);
  {
    auto store = rpl::learner::PolicyStore::Open(
        {.directory = (dir / "store").string(),
         .signing_key = std::make_shared<const rpl::SigningKey>(*key)});
    ASSERT_TRUE(store.ok()) << store.status();
    for (uint64_t seed = 1; seed <= 2; ++seed) {
      rpl::learner::AgentPolicy p;
      p.actor = *rpl::policy::Mlp::Create({6, 8, rpl::policy::kHeadSize}, {.seed = seed});
      ASSERT_TRUE((*store)->Publish(p).ok());
    }
  }
  const std::string store_arg = " --store " + (dir / "store").string();
  Result r = Rpl("policy rollback" + store_arg + " --to 1 --key " + key_path + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto rj = nlohmann::json::parse(r.out);
  EXPECT_EQ(rj["version"], 3);
  EXPECT_EQ(rj["rollback"], true);
  EXPECT_EQ(rj["rollback_to_version"], 1);
  EXPECT_EQ(rj["signing_key_id"], kj["key_id"]);
  Result l = Rpl("policy list" + store_arg + " --key " + key_path + " --json");
  ASSERT_EQ(l.exit_code, 0) << l.out;
  const auto lj = nlohmann::json::parse(l.out);
  ASSERT_EQ(lj.size(), 3u);
  EXPECT_EQ(lj[2]["rollback"], true);
  // A version that is not there, and a key that did not sign the store.
  Result missing = Rpl("policy rollback" + store_arg + " --to 9 --key " + key_path);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_THAT(missing.out, HasSubstr("version 9 is not published"));
  ASSERT_EQ(Rpl("keygen --out " + (dir / "other").string() + " --force").exit_code, 0);
  Result wrong = Rpl("policy list" + store_arg + " --key " +
                     (dir / "other" / rpl::kPrivateKeyFileName).string());
  EXPECT_EQ(wrong.exit_code, 1);
  EXPECT_THAT(wrong.out, HasSubstr("signed by key"));
}

}  // namespace
}  // namespace rpl
