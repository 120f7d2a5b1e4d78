// The web dashboard of `rpl fleet up` in a real browser: the fleet (two rpl-actor processes of
// two vehicles on a 60-s route at 50 x real time) runs in a temp dir on its own DDS domain;
// tests/web_dashboard_test.js loads the address fleet.json names in headless Chromium
// (playwright-core), waits for every vehicle's figures, checks the running MPG shown per
// vehicle against the actors' /metrics, the baselines, versions, fleet MPG and the learning
// curve, and saves a screenshot (web_dashboard.png in the test's temp dir).
//
// Needs /usr/bin/chromium and node (`bash scripts/setup.sh` installs both) and the npm package
// playwright-core, which the test installs into BUILD/web_test when it is missing.
#include <signal.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;

constexpr char kChromium[] = "/usr/bin/chromium";
constexpr char kPlaywrightVersion[] = "1.57.0";

// `name` on PATH, or "".
std::string OnPath(const std::string& name) {
  const char* path = std::getenv("PATH");
  for (const auto& dir : absl::StrSplit(path ? path : "/usr/bin:/bin", ':')) {
    const fs::path p = fs::path(std::string(dir)) / name;
    if (!dir.empty() && access(p.c_str(), X_OK) == 0) return p.string();
  }
  return "";
}

// playwright-core under BUILD/web_test/node_modules, installed with npm when missing (into a
// fresh directory renamed into place, so an interrupted install is never half-used).
std::string EnsurePlaywright(const std::string& npm, std::string* error) {
  const fs::path root = fs::path(RPL_BINARY_DIR) / "web_test";
  const fs::path module = root / "node_modules" / "playwright-core";
  if (fs::exists(module / "package.json")) return module.string();
  const fs::path staging = fs::path(RPL_BINARY_DIR) / absl::StrCat("web_test.tmp.", getpid());
  fs::remove_all(staging);
  fs::create_directories(staging);
  const std::string log = (staging / "npm.log").string();
  const std::string cmd =
      absl::StrCat("'", npm, "' install --prefix '", staging.string(), "' --no-audit --no-fund ",
                   "--loglevel=error playwright-core@", kPlaywrightVersion, " > '", log, "' 2>&1");
  if (std::system(cmd.c_str()) != 0 || !fs::exists(staging / "node_modules" / "playwright-core")) {
    *error = absl::StrCat("npm install playwright-core failed (", cmd, "): ", ReadFile(log));
    return "";
  }
  std::error_code ec;
  fs::rename(staging, root, ec);  // another run may have won the race; either copy will do
  fs::remove_all(staging, ec);
  return fs::exists(module / "package.json") ? module.string() : "";
}

class WebDashboardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / absl::StrCat("web_dashboard_", getpid());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    dds_config_ = testing_dds::UseLoopbackDdsConfig("web_dashboard");
    domain_ = testing_dds::DomainIdForCurrentTest("web_dashboard");
  }
  void TearDown() override {
    fs::remove(dds_config_);
    if (!HasFailure()) fs::remove_all(dir_ / "out");  // keeps the screenshot
  }
  fs::path dir_;
  std::string dds_config_;
  int domain_ = 0;
};

TEST_F(WebDashboardTest, ShowsEveryVehiclesFiguresAsTheActorsReportThem) {
  const std::string node = OnPath("node"), npm = OnPath("npm");
  ASSERT_TRUE(access(kChromium, X_OK) == 0 && !node.empty() && !npm.empty())
      << "the browser test needs " << kChromium << ", node and npm (found: chromium "
      << (access(kChromium, X_OK) == 0 ? "yes" : "no") << ", node '" << node << "', npm '" << npm
      << "'); `bash scripts/setup.sh` installs them";
  std::string npm_error;
  const std::string playwright = EnsurePlaywright(npm, &npm_error);
  ASSERT_NE(playwright, "") << npm_error;

  // A 60-s route: a drive ends about every 1.5 s at 50 x real time.
  const fs::path route = dir_ / "route.csv";
  {
    std::ofstream r(route);
    r << "time_s,speed_mps\n";
    for (int t = 0; t <= 60; ++t) {
      const double v = t < 12 ? 12.0 * t / 12 : t < 45 ? 12.0 : t < 57 ? 12.0 * (57 - t) / 12 : 0.0;
      r << t << "," << v << "\n";
    }
  }
  const fs::path config = dir_ / "fleet.yaml";
  std::ofstream(config) << "agent: rpl\ndds:\n  domain_id: " << domain_ << "\n"
                        << "replay:\n  sequence_length: 16\n  rate_limiter:\n"
                        << "    min_size_to_sample: 16\n"
                        << "learner:\n  batch_transitions: 160\n  publish_every_updates: 5\n"
                        << "  mpo:\n    hidden_sizes: [16, 16]\n    num_samples: 4\n"
                        << "actor:\n  routes: [" << route.string() << "]\n"
                        << "  realtime_factor: 50\n  eval_every_episodes: 2\n"
                        << "  chunk_steps: 25\n";
  Child fleet;
  ASSERT_TRUE(fleet.Spawn({RPL_CLI, "fleet", "up", "--config", config.string(), "--actors", "2",
                           "--vehicles-per-actor", "2", "--out", (dir_ / "out").string(),
                           "--dashboard", "127.0.0.1:0", "--progress-every", "5"},
                          (dir_ / "fleet.err").string()));
  const std::string dashboard = fleet.WaitForLine("rpl fleet: dashboard on ", absl::Seconds(120));
  const std::string running = fleet.WaitForLine("rpl fleet: running", absl::Seconds(30));
  if (dashboard.empty() || running.empty()) {
    fleet.Signal(SIGINT);
    fleet.Wait(absl::Seconds(120));
    FAIL() << "rpl fleet up did not start: " << ReadFile((dir_ / "fleet.err").string());
  }
  const fs::path fleet_json = dir_ / "out" / "fleet.json";
  const auto info = nlohmann::json::parse(ReadFile(fleet_json.string()));
  EXPECT_EQ(info["dashboard"], dashboard);
  EXPECT_EQ(dashboard.rfind("http://127.0.0.1:", 0), 0u) << dashboard;

  const fs::path screenshot = dir_ / "web_dashboard.png";
  Child browser;
  ASSERT_TRUE(browser.Spawn({node, std::string(RPL_SOURCE_DIR) + "/tests/web_dashboard_test.js",
                             playwright, kChromium, fleet_json.string(), "4", screenshot.string()},
                            (dir_ / "browser.err").string()));
  browser.ReadToEnd(absl::Seconds(400));
  const int browser_exit = browser.Wait(absl::Seconds(10));
  // Progress lines are read as they come so that the pipe never fills.
  fleet.Signal(SIGINT);
  fleet.ReadToEnd(absl::Seconds(120));
  const int fleet_exit = fleet.Wait(absl::Seconds(10));

  EXPECT_EQ(browser_exit, 0) << "stdout: " << absl::StrJoin(browser.lines(), "\n")
                             << "\nstderr: " << ReadFile((dir_ / "browser.err").string());
  if (browser_exit == 0) std::printf("dashboard read: %s\n", browser.lines().back().c_str());
  EXPECT_EQ(fleet_exit, 0) << ReadFile((dir_ / "fleet.err").string());
  // A PNG.
  const std::string png = ReadFile(screenshot.string());
  ASSERT_GT(png.size(), 1000u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  std::printf("screenshot: %s\n", screenshot.c_str());
}

}  // namespace
}  // namespace rpl
