// dashboards/rpl-fleet.json against a real Prometheus scraping a short local fleet: every PromQL
// expression in the dashboard (each panel target's `expr`, and the template variable queries)
// returns at least one series.
//
// The fleet, as processes on loopback: rpl-replay, rpl-learner (tiny networks), two rpl-actor
// processes of two vehicles on a 60-s route at 50 x real time (an evaluation drive every second
// episode), over real Cyclone DDS (this test's own domain) and real gRPC, plus a thread calling
// the policy API (the actors only hold WatchPolicies streams open, which are counted when they
// end) and a real Prometheus server scraping everything every second. `$vehicle` becomes a
// regex of the vehicles the `vehicle` variable finds, `$__rate_interval` 10s.
#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_replace.h"
#include "actor/policy_client.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/dds_test_util.h"
#include "tests/process_util.h"
#include "tests/prometheus_util.h"
#include "tests/local_fleet_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;
using testing_process::ReadFile;
using testing_prometheus::PrometheusServer;

constexpr int kActors = 2;
constexpr int kVehiclesPerActor = 2;
constexpr char kRateInterval[] = "10s";
constexpr char kInterval[] = "5s";
const nlohmann::json::json_pointer kDatasourceUid("/datasource/uid");

// One PromQL expression of the dashboard and where it sits.
struct Query {
  std::string where;  // "panel 'TITLE' target A", "variable vehicle"
  std::string expr;
};

// Every panel (rows' nested panels too) of a dashboard.
void CollectPanels(const nlohmann::json& panels, std::vector<const nlohmann::json*>* out) {
  if (!panels.is_array()) return;
  for (const nlohmann::json& p : panels) {
    out->push_back(&p);
    if (p.contains("panels")) CollectPanels(p["panels"], out);
  }
}

// A template variable query as PromQL: label_values(METRIC, LABEL) asks whether METRIC has
// series with LABEL (count by (LABEL) (METRIC)); label_values(LABEL) any series with it;
// query_result(EXPR) is EXPR; anything else is taken as PromQL. Empty for the (unsupported)
// metrics(...) and label_names(...).
std::string VariablePromQL(const std::string& q, std::string* label) {
  auto inside = [&](const std::string& fn) -> std::optional<std::string> {
    if (q.rfind(fn + "(", 0) != 0 || q.back() != ')') return std::nullopt;
    return q.substr(fn.size() + 1, q.size() - fn.size() - 2);
  };
  if (auto args = inside("label_values")) {
    const size_t comma = args->rfind(',');
    if (comma == std::string::npos) {
      *label = std::string(absl::StripAsciiWhitespace(*args));
      return absl::StrCat("count by (", *label, ") ({", *label, "!=\"\"})");
    }
    *label = std::string(absl::StripAsciiWhitespace(args->substr(comma + 1)));
    return absl::StrCat("count by (", *label, ") (", args->substr(0, comma), ")");
  }
  if (auto args = inside("query_result")) return *args;
  if (q.rfind("metrics(", 0) == 0 || q.rfind("label_names(", 0) == 0) return "";
  return q;
}

// Grafana's variables in an expression, replaced; `vars` maps a name to its value.
std::string Substitute(std::string expr, const std::map<std::string, std::string>& vars) {
  for (const auto& [name, value] : vars) {
    expr = absl::StrReplaceAll(expr, {{"${" + name + "}", value}, {"[[" + name + "]]", value}});
    // $name, not followed by more of a name ($vehicle_x is another variable).
    const std::string token = "$" + name;
    for (size_t at = expr.find(token); at != std::string::npos; at = expr.find(token, at)) {
      const size_t end = at + token.size();
      if (end < expr.size() && (std::isalnum(static_cast<unsigned char>(expr[end])) ||
                                expr[end] == '_')) {
        at = end;
        continue;
      }
      expr.replace(at, token.size(), value);
      at += value.size();
    }
  }
  return expr;
}

// Reads the lines `c` printed so far: a child whose stdout pipe is full blocks.
void Drain(Child* c) {
  while (!c->ReadLine(absl::Milliseconds(1)).empty()) {
  }
}

// Signals `c`, reads its stdout until it closes, and returns its exit status (-1: killed at
// the timeout).
int Stop(Child* c, int sig, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  c->Signal(sig);
  c->ReadToEnd(timeout);
  return c->Wait(std::max(deadline - absl::Now(), absl::Seconds(1)));
}

std::string RegexEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (std::string_view(".+*?()[]{}|^$\\").find(c) != std::string_view::npos) out += '\\';
    out += c;
  }
  return out;
}

class DashboardTest : public testing_fleet::LocalFleetTest {
 protected:
  // A 60-s route: episodes end about every 1.5 s at 50 x real time.
  void SetUp() override { SetUpFleet("dashboard_test", 60, 12.0); }
};

TEST_F(DashboardTest, EveryQueryOfTheFleetDashboardReturnsSeries) {
  // The dashboard and its queries.
  std::ifstream in(RPL_DASHBOARD);
  ASSERT_TRUE(in) << RPL_DASHBOARD;
  const nlohmann::json dash = nlohmann::json::parse(in, nullptr, false);
  ASSERT_FALSE(dash.is_discarded()) << RPL_DASHBOARD << " is not JSON";
  EXPECT_EQ(dash.value("uid", ""), "rpl-fleet");
  EXPECT_GE(dash.value("schemaVersion", 0), 36);

  std::vector<const nlohmann::json*> panels;
  CollectPanels(dash["panels"], &panels);
  std::vector<Query> queries;
  std::set<std::string> titles;
  for (const nlohmann::json* p : panels) {
    const std::string title = p->value("title", "");
    if (p->value("type", "") == "row") continue;
    EXPECT_TRUE(titles.insert(title).second) << "two panels titled '" << title << "'";
    // The datasource convention (dashboards/README.md): the Prometheus datasource of uid
    // "prometheus", on the panel and on every target.
    EXPECT_EQ(p->value(kDatasourceUid, ""), "prometheus") << title;
    ASSERT_TRUE(p->contains("targets") && !(*p)["targets"].empty()) << "panel '" << title
                                                                    << "' has no query";
    for (const nlohmann::json& t : (*p)["targets"]) {
      EXPECT_EQ(t.value(kDatasourceUid, ""), "prometheus") << title;
      const std::string expr = t.value("expr", "");
      EXPECT_NE(expr, "") << "panel '" << title << "' target " << t.value("refId", "?");
      if (!expr.empty()) {
        queries.push_back({absl::StrCat("panel '", title, "' target ", t.value("refId", "?")),
                           expr});
      }
    }
  }
  ASSERT_GE(queries.size(), 30u) << "fewer queries than the dashboard has";

  // Template variables: PromQL of each query variable (run first; `vehicle` gives the regex).
  std::vector<std::pair<Query, std::string>> variables;  // (query, the label it lists)
  for (const nlohmann::json& v : dash["templating"]["list"]) {
    if (v.value("type", "") != "query") continue;
    EXPECT_EQ(v.value(kDatasourceUid, ""), "prometheus") << v.value("name", "");
    std::string q = v["query"].is_object() ? v["query"].value("query", "")
                                           : v["query"].get<std::string>();
    std::string label;
    const std::string promql = VariablePromQL(q, &label);
    ASSERT_NE(promql, "") << "variable " << v.value("name", "") << ": " << q;
    variables.push_back({{absl::StrCat("variable ", v.value("name", "")), promql}, label});
  }
  ASSERT_EQ(variables.size(), 1u);
  ASSERT_EQ(variables[0].first.where, "variable vehicle");
  ASSERT_EQ(variables[0].second, "vehicle");

  StartReplay("sequence_length: 16\ndiscount: 0.95\ntable:\n  max_size: 100000\n"
              "rate_limiter:\n  min_size_to_sample: 16\n");
  if (HasFatalFailure()) return;
  // Learner: tiny networks, quick updates on two cores.
  StartLearner(
      "batch_transitions: 128\nsequence_length: 16\n"
      "publish_every_updates: 20\ncheckpoint_every_updates: 1000\n"
      "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 3\n"
      "mpo:\n  hidden_sizes: [16, 16]\n  num_samples: 4\n  discount: 0.95\n");
  if (HasFatalFailure()) return;
  // Actors.
  std::vector<std::pair<std::string, std::string>> targets = {{"rpl-replay", replay_metrics_},
                                                              {"rpl-learner", learner_metrics_}};
  std::set<std::string> vehicles;
  for (int a = 0; a < kActors; ++a) {
    const std::string id = absl::StrCat("a", a);
    StartActor(id, kVehiclesPerActor,
               absl::StrCat("chunk_steps: 25\nnoise: true\neval_every_episodes: 2\n"
                            "realtime_factor: 50\nseed: ", 21 + a, "\n"));
    if (HasFatalFailure()) return;
    // One job per process (the helper's config); rpl fleet up names them rpl-actor + actor.
    targets.push_back({absl::StrCat("rpl-actor-", id), actor_metrics_.back()});
    for (int i = 0; i < kVehiclesPerActor; ++i) vehicles.insert(absl::StrCat(id, "-v", i));
  }
  Child& replay = replay_;
  Child& learner = learner_;
  std::vector<std::unique_ptr<Child>>& actors = actors_;
  const std::string& policy_address = policy_address_;
  const TlsConfig tls = ClientTls("operator");  // fleet-wide: any vehicle id
  auto prometheus = PrometheusServer::Start(targets, dir_ / "prometheus");
  ASSERT_NE(prometheus, nullptr);

  // Policy API calls besides the actors' watch streams (which count only when they end).
  std::atomic<bool> stop_calls{false};
  std::thread caller([&] {
    auto client = actor::PolicyClient::Create(
        {.server_address = policy_address, .vehicle_id = "dashboard-test", .tls = tls});
    if (!client.ok()) return;
    while (!stop_calls.load()) {
      (void)(*client)->CheckForUpdate(0);
      (void)(*client)->FetchLatest();
      absl::SleepFor(absl::Milliseconds(200));
    }
  });
  struct JoinOnExit {
    std::atomic<bool>* stop;
    std::thread* t;
    ~JoinOnExit() {
      stop->store(true);
      if (t->joinable()) t->join();
    }
  } join_on_exit{&stop_calls, &caller};

  // The vehicle variable lists every vehicle.
  const nlohmann::json listed =
      prometheus->WaitForSeries(variables[0].first.expr, vehicles.size(), absl::Seconds(40));
  std::set<std::string> found;
  for (const nlohmann::json& s : listed) found.insert(s["metric"].value("vehicle", ""));
  ASSERT_EQ(found, vehicles) << listed.dump();
  std::vector<std::string> escaped;
  for (const std::string& v : found) escaped.push_back(RegexEscape(v));
  const std::map<std::string, std::string> vars = {{"vehicle", absl::StrJoin(escaped, "|")},
                                                   {"__rate_interval", kRateInterval},
                                                   {"__interval", kInterval},
                                                   {"__range", "1m"}};
  for (Query& q : queries) {
    q.expr = Substitute(q.expr, vars);
    EXPECT_EQ(q.expr.find('$'), std::string::npos) << q.where << ": a variable left in "
                                                    << q.expr;
  }
  queries.insert(queries.begin(), variables[0].first);

  // Every query until each returns series in one pass (the evaluation drives, the learner's
  // versions and two scrapes within the rate window take some seconds).
  std::map<std::string, std::string> failing;  // where -> why
  std::map<std::string, nlohmann::json> results;
  const absl::Time deadline = absl::Now() + absl::Seconds(60);
  do {
    failing.clear();
    for (const Query& q : queries) {
      auto r = prometheus->Query(q.expr);
      if (!r.ok()) {
        failing[q.where] = absl::StrCat(q.expr, ": ", r.status().message());
      } else if (r->empty()) {
        failing[q.where] = absl::StrCat(q.expr, ": no series");
      } else {
        results[q.where] = *r;
      }
    }
    Drain(&learner);
    Drain(&replay);
    for (auto& a : actors) Drain(a.get());
    if (!failing.empty()) absl::SleepFor(absl::Seconds(1));
  } while (!failing.empty() && absl::Now() < deadline);
  for (const auto& [where, why] : failing) ADD_FAILURE() << where << ": " << why;
  std::printf("%zu queries, every one with series: %s\n", queries.size(),
              failing.empty() ? "yes" : "no");

  // A few values that have to make sense, besides being there.
  auto value = [&](const std::string& where) {
    auto it = results.find(where);
    return it == results.end() || it->second.empty() ? -1.0
                                                     : PrometheusServer::Value(it->second[0]);
  };
  const double rollout = value("panel 'Rollout progress' target A");
  EXPECT_GE(rollout, 0.0);
  EXPECT_LE(rollout, 1.0);
  EXPECT_EQ(value("panel 'Vehicles behind the latest version' target B"),
            double(vehicles.size()));
  auto baselines = prometheus->Query("rpl_vehicle_baseline_mpg");
  ASSERT_TRUE(baselines.ok()) << baselines.status();
  EXPECT_EQ(baselines->size(), vehicles.size()) << baselines->dump();
  for (const nlohmann::json& s : *baselines) {
    EXPECT_GT(PrometheusServer::Value(s), 1.0) << s.dump();
    EXPECT_LT(PrometheusServer::Value(s), 30.0) << s.dump();
  }
  if (HasFailure()) {
    ADD_FAILURE() << "learner: " << Logs("learner") << "\nactor a0: " << Logs("actor-a0");
  }

  // Stop every process.
  stop_calls.store(true);
  caller.join();
  for (int a = 0; a < kActors; ++a) {
    EXPECT_EQ(Stop(actors[a].get(), SIGINT, absl::Seconds(30)), 0)
        << Logs(absl::StrCat("actor-a", a));
  }
  EXPECT_EQ(Stop(&learner, SIGINT, absl::Seconds(60)), 0) << Logs("learner");
  EXPECT_EQ(Stop(&replay, SIGINT, absl::Seconds(30)), 0) << Logs("replay");
}

}  // namespace
}  // namespace rpl
