// Fault injection: a network partition. One rpl-actor runs in a network namespace of its own
// (tests/netns_util.h: a veth pair on a private /30), rpl-replay, rpl-learner and a second
// rpl-actor in the host namespace, bound to the host end of the veth; Cyclone DDS on the veth
// addresses (unicast peers, no multicast), this test's own domain; the cut actor's gRPC policy
// address is the learner through the veth. The cut is `ip link set <veth> down` on the
// namespace's end for kCut (60 s, as the reliability issue asks), the heal `up`.
//
// Checks:
// - the other actor keeps feeding the replay service during the cut, and loses nothing;
// - the cut actor keeps running, and after the heal its experience arrives again;
// - per vehicle of the cut actor, the replay's accounting against what the actor published:
//   every step not accepted is counted by the actor as dropped
//   (rpl_actor_experience_dropped_steps_total == published - accepted), and nothing is lost when
//   what it published during the cut fits its resend buffer (`resend_buffer_steps`);
// - no step arrives twice; every process exits 0 on SIGINT.
// Measured (printed as "fault-result partition ..."): steps published during the cut, steps
// lost, time from the heal to the first chunk the replay accepted from the cut actor, and to
// full catch-up (accepted + dropped = published at the heal).
//
// Needs root and iproute2 (`ip netns`); skips saying why otherwise. Namespaces and links are
// removed at the end, also when the test fails; those of a crashed earlier run by name.
#include <signal.h>
#include <stdlib.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "tests/dds_test_util.h"
#include "tests/local_fleet_util.h"
#include "tests/netns_util.h"
#include "tests/process_util.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using testing_process::Child;

// How long the actor is cut off (the issue asks for 60 s).
constexpr absl::Duration kCut = absl::Seconds(60);
// The cut actor's resend buffer: room for everything it publishes during kCut (2 vehicles at
// 10 x real time, 5 steps a simulated second: 100 steps a second, 6,000 in 60 s).
constexpr int kResendBufferSteps = 20000;
// How long after the heal the cut actor has to catch up.
constexpr absl::Duration kCatchUpTimeout = absl::Seconds(15);
constexpr int kVehiclesPerActor = 2;

// Per-vehicle values of metric `name` at `address` (label "vehicle"); "" holds the sum of the
// samples without that label. nullopt when the endpoint cannot be scraped.
std::optional<std::map<std::string, double>> Scrape(const std::string& address,
                                                    const std::string& name) {
  auto body = HttpGet(address, "/metrics", absl::Seconds(2));
  if (!body.ok()) return std::nullopt;
  std::map<std::string, double> out;
  for (const MetricSample& s : ParseMetrics(*body)) {
    if (s.name != name) continue;
    auto it = s.labels.find("vehicle");
    out[it == s.labels.end() ? "" : it->second] += s.value;
  }
  return out;
}

double SumWithPrefix(const std::map<std::string, double>& m, const std::string& prefix) {
  double sum = 0;
  for (const auto& [k, v] : m) {
    if (k.rfind(prefix, 0) == 0) sum += v;
  }
  return sum;
}

class FaultPartitionTest : public testing_fleet::LocalFleetTest {
 protected:
  void SetUp() override {
    const std::string why = testing_netns::NetnsUnavailable();
    if (!why.empty()) GTEST_SKIP() << "network namespaces unavailable: " << why;
    testing_netns::RemoveStaleNamespaces();
    SetUpFleet("fault_partition", 200, 16.0);
    const absl::Status s = ns_.Create(0, std::hash<std::string>()(dir_.string()));
    ASSERT_TRUE(s.ok()) << s;
    host_ = ns_.host_address();
    const std::vector<std::string> peers = {ns_.host_address(), ns_.ns_address()};
    host_dds_ = (dir_ / "dds-host.xml").string();
    ns_dds_ = (dir_ / "dds-ns.xml").string();
    std::ofstream(host_dds_) << testing_netns::DdsConfigOn(ns_.host_address(), peers);
    std::ofstream(ns_dds_) << testing_netns::DdsConfigOn(ns_.ns_address(), peers);
    setenv("CYCLONEDDS_URI", host_dds_.c_str(), 1);
  }
  void TearDown() override {
    // The processes first (a namespace lives on while a process is in it), then the links.
    for (auto& a : actors_) a->Kill();
    learner_.Kill();
    replay_.Kill();
    ns_.Remove();
    if (!dds_config_.empty()) LocalFleetTest::TearDown();
  }

  // Whether this rpl-actor knows `resend_buffer_steps` (`--check-config` of a config with it).
  bool ActorHasResendBuffer() {
    const fs::path path = dir_ / "resend-probe.yaml";
    std::ofstream(path) << "actor_id: probe\nvehicles: 1\nagent: rpl\nroutes: [" << route_path()
                        << "]\nresend_buffer_steps: " << kResendBufferSteps << "\n";
    Child c;
    c.Spawn({RPL_ACTOR, "--config", path.string(), "--check-config"}, Err("resend-probe"));
    c.ReadToEnd(absl::Seconds(10));
    return c.Wait(absl::Seconds(10)) == 0;
  }

  testing_netns::IsolatedNamespace ns_;
  std::string host_dds_, ns_dds_;
};

// "final <vehicle> steps S experience_steps E episodes N" lines -> vehicle -> E.
std::map<std::string, double> FinalPublished(Child* c) {
  std::map<std::string, double> out;
  for (const std::string& line : c->lines()) {
    std::vector<std::string> w = absl::StrSplit(line, ' ');
    double n = 0;
    if (w.size() >= 6 && w[0] == "final" && w[4] == "experience_steps" &&
        absl::SimpleAtod(w[5], &n)) {
      out[w[1]] = n;
    }
  }
  return out;
}

TEST_F(FaultPartitionTest, CutActorLosesNothingWithinItsResendBufferAndCountsEveryDrop) {
  const bool resend_buffer = ActorHasResendBuffer();
  if (!resend_buffer) {
    std::printf("note: this rpl-actor has no resend_buffer_steps; running without it\n");
  }
  StartReplay("sequence_length: 16\ndiscount: 0.95\ntable:\n  max_size: 400000\n"
              "rate_limiter:\n  min_size_to_sample: 32\n");
  if (HasFatalFailure()) return;
  StartLearner(
      "batch_transitions: 240\nsequence_length: 16\n"
      "publish_every_updates: 20\ncheckpoint_every_updates: 1000\n"
      "critic_loss_threshold: 1.0e9\ngate_min_updates: 0\nseed: 5\n"
      "mpo:\n  hidden_sizes: [32, 32]\n  num_samples: 8\n  discount: 0.95\n");
  if (HasFatalFailure()) return;
  const std::string actor_settings =
      "chunk_steps: 25\nnoise: true\neval_every_episodes: 0\nrealtime_factor: 10\n";
  StartActor("a0", kVehiclesPerActor, actor_settings + "seed: 31\n");
  if (HasFatalFailure()) return;
  StartActor("cut", kVehiclesPerActor,
             actor_settings + "seed: 32\n" +
                 (resend_buffer ? absl::StrCat("resend_buffer_steps: ", kResendBufferSteps, "\n")
                                : std::string()),
             ns_.Launcher({"CYCLONEDDS_URI=" + ns_dds_}), ns_.ns_address());
  if (HasFatalFailure()) return;
  Child& host_actor = *actors_[0];
  Child& cut_actor = *actors_[1];
  const std::string cut_metrics = actor_metrics_[1];
  const std::string accepted_metric = "rpl_replay_vehicle_steps_accepted_total";
  // The processes' stdout, read as the test goes: a pipe nobody reads fills and blocks the
  // process (the learner prints a line per published version, the actors one per applied one).
  auto drain = [&] {
    learner_.ReadAvailable();
    for (auto& a : actors_) a->ReadAvailable();
  };
  auto accepted = [&] {
    drain();
    return Scrape(replay_metrics_, accepted_metric);
  };

  // Warm-up: both actors' experience arrives, the cut actor applied a version through the veth.
  absl::Time deadline = absl::Now() + absl::Seconds(30);
  bool warm = false, cut_applied = false;
  while (absl::Now() < deadline && !warm) {
    cut_applied = cut_applied || !cut_actor.WaitForPrefix("applied policy version ",
                                                          absl::Milliseconds(200)).empty();
    auto a = accepted();
    warm = cut_applied && a && SumWithPrefix(*a, "a0-") > 0 && SumWithPrefix(*a, "cut-") > 0;
  }
  ASSERT_TRUE(warm) << "cut actor applied a version: " << cut_applied << "\n"
                    << Logs("actor-cut") << Logs("replay");

  // The cut.
  auto published_at_cut = Scrape(cut_metrics, "rpl_vehicle_experience_steps_total");
  auto steps_at_cut = Scrape(cut_metrics, "rpl_vehicle_steps_total");
  ASSERT_TRUE(published_at_cut && steps_at_cut);
  auto accepted_at_cut = accepted();
  ASSERT_TRUE(accepted_at_cut);
  ASSERT_TRUE(ns_.Cut().ok());
  const absl::Time cut = absl::Now();
  absl::Time last_cut_accept = cut;
  double cut_accepted = SumWithPrefix(*accepted_at_cut, "cut-");
  while (absl::Now() < cut + kCut) {
    absl::SleepFor(std::min(absl::Seconds(1), cut + kCut - absl::Now()));
    if (auto a = accepted(); a && SumWithPrefix(*a, "cut-") != cut_accepted) {
      cut_accepted = SumWithPrefix(*a, "cut-");
      last_cut_accept = absl::Now();
    }
    ASSERT_TRUE(cut_actor.Running()) << "the cut actor exited during the cut\n"
                                     << Logs("actor-cut");
    ASSERT_TRUE(host_actor.Running()) << Logs("actor-a0");
  }
  auto accepted_before_heal = accepted();
  ASSERT_TRUE(accepted_before_heal);
  const double host_fed = SumWithPrefix(*accepted_before_heal, "a0-") -
                          SumWithPrefix(*accepted_at_cut, "a0-");
  // At 10 x real time each vehicle publishes 50 steps a second; demand a fifth of it.
  EXPECT_GT(host_fed, 10.0 * kVehiclesPerActor * absl::ToDoubleSeconds(kCut))
      << "the other actor did not keep feeding the replay during the cut";
  const double cut_accepted_at_heal = SumWithPrefix(*accepted_before_heal, "cut-");

  // The heal.
  ASSERT_TRUE(ns_.Heal().ok());
  const absl::Time heal = absl::Now();
  std::optional<std::map<std::string, double>> published_at_heal, steps_at_heal;
  while (!published_at_heal && absl::Now() < heal + absl::Seconds(5)) {
    published_at_heal = Scrape(cut_metrics, "rpl_vehicle_experience_steps_total");
    steps_at_heal = Scrape(cut_metrics, "rpl_vehicle_steps_total");
  }
  ASSERT_TRUE(published_at_heal && steps_at_heal) << "the cut actor's metrics after the heal";
  const double published_during_cut =
      SumWithPrefix(*published_at_heal, "") - SumWithPrefix(*published_at_cut, "");
  const double driven_during_cut =
      SumWithPrefix(*steps_at_heal, "") - SumWithPrefix(*steps_at_cut, "");
  const double published_heal_total = SumWithPrefix(*published_at_heal, "");

  // Recovery: the first chunk accepted from the cut actor, then catch-up.
  absl::Time first_chunk = absl::InfiniteFuture(), caught_up = absl::InfiniteFuture();
  double dropped = 0;
  while (absl::Now() < heal + kCatchUpTimeout && caught_up == absl::InfiniteFuture()) {
    auto a = accepted();
    auto d = Scrape(cut_metrics, "rpl_actor_experience_dropped_steps_total");
    if (a) {
      const double now_accepted = SumWithPrefix(*a, "cut-");
      if (first_chunk == absl::InfiniteFuture() && now_accepted > cut_accepted_at_heal) {
        first_chunk = absl::Now();
      }
      if (d) dropped = SumWithPrefix(*d, "");
      if (now_accepted + dropped >= published_heal_total) caught_up = absl::Now();
    }
    if (caught_up == absl::InfiniteFuture()) absl::SleepFor(absl::Milliseconds(100));
  }
  // What the actor reports just before it stops (it cannot be scraped afterwards).
  auto dropped_final = Scrape(cut_metrics, "rpl_actor_experience_dropped_steps_total");
  auto resend_steps = Scrape(cut_metrics, "rpl_actor_resend_buffer_steps");
  auto resent = Scrape(cut_metrics, "rpl_actor_experience_resent_steps_total");
  auto backpressure = Scrape(cut_metrics, "rpl_actor_experience_backpressure_waits_total");

  // Stop the actors: they flush and print what each vehicle published.
  for (Child* c : {&cut_actor, &host_actor}) {
    c->Signal(SIGINT);
    c->ReadToEnd(absl::Seconds(20));
  }
  EXPECT_EQ(cut_actor.Wait(absl::Seconds(20)), 0) << Logs("actor-cut");
  EXPECT_EQ(host_actor.Wait(absl::Seconds(20)), 0) << Logs("actor-a0");
  const std::map<std::string, double> cut_published = FinalPublished(&cut_actor);
  const std::map<std::string, double> host_published = FinalPublished(&host_actor);
  ASSERT_EQ(cut_published.size(), size_t(kVehiclesPerActor)) << Logs("actor-cut");
  ASSERT_EQ(host_published.size(), size_t(kVehiclesPerActor)) << Logs("actor-a0");

  // The replay's accounting, once it has taken what is coming.
  std::map<std::string, double> acc, missing, dups;
  double last_total = -1;
  absl::Time stable_since = absl::Now();
  const absl::Time settle_until = absl::Now() + absl::Seconds(10);
  while (absl::Now() < settle_until) {
    auto a = accepted();
    auto m = Scrape(replay_metrics_, "rpl_replay_vehicle_missing_steps_total");
    auto d = Scrape(replay_metrics_, "rpl_replay_vehicle_duplicate_steps_total");
    ASSERT_TRUE(a && m && d);
    acc = *a, missing = *m, dups = *d;
    bool all = true;
    for (const auto* p : {&cut_published, &host_published}) {
      for (const auto& [v, n] : *p) all = all && acc[v] >= n;
    }
    const double total = SumWithPrefix(acc, "");
    if (total != last_total) stable_since = absl::Now();
    last_total = total;
    if (all || absl::Now() - stable_since > absl::Seconds(2)) break;
    absl::SleepFor(absl::Milliseconds(200));
  }

  // The other actor: nothing lost.
  for (const auto& [v, n] : host_published) {
    EXPECT_EQ(acc[v], n) << v << " (host namespace): replay accepted " << acc[v] << " of " << n;
    EXPECT_EQ(missing[v], 0) << v;
    EXPECT_EQ(dups[v], 0) << v;
  }
  // The cut actor: every step not accepted is counted as dropped.
  const std::optional<std::map<std::string, double>>& drops = dropped_final;
  double lost = 0, missing_cut = 0;
  for (const auto& [v, n] : cut_published) {
    lost += n - acc[v];
    missing_cut += missing[v];
    EXPECT_EQ(dups[v], 0) << v << ": steps accepted twice";
    EXPECT_LE(acc[v], n) << v;
  }
  const bool has_drop_metric = drops && !drops->empty();
  const bool per_vehicle_drops = has_drop_metric && !drops->count("");
  const double dropped_total = has_drop_metric ? SumWithPrefix(*drops, "") : 0;
  if (lost > 0) {
    EXPECT_TRUE(has_drop_metric)
        << "the cut actor exports no rpl_actor_experience_dropped_steps_total: " << lost
        << " lost steps are counted nowhere on the actor";
  }
  if (per_vehicle_drops) {
    for (const auto& [v, n] : cut_published) {
      const double d = drops->count(v) ? drops->at(v) : 0;
      EXPECT_EQ(d, n - acc[v]) << v << ": published " << n << ", accepted " << acc[v]
                               << ", counted as dropped " << d;
    }
  } else {
    EXPECT_EQ(dropped_total, lost) << "published - accepted over the cut actor's vehicles is "
                                   << lost << ", counted as dropped " << dropped_total;
  }
  if (published_during_cut <= kResendBufferSteps) {
    EXPECT_EQ(lost, 0) << "the cut actor published " << published_during_cut
                       << " steps during the cut, within its resend buffer of "
                       << kResendBufferSteps << " (configured: " << resend_buffer
                       << "), yet the replay lacks " << lost << " (counted missing by the replay: "
                       << missing_cut << ")";
  }
  EXPECT_NE(first_chunk, absl::InfiniteFuture())
      << "no chunk of the cut actor accepted within " << kCatchUpTimeout << " of the heal";

  auto seconds_or_never = [](absl::Time t, absl::Time from) {
    return t == absl::InfiniteFuture() ? std::string("never")
                                       : absl::StrFormat("%.2f", absl::ToDoubleSeconds(t - from));
  };
  std::printf(
      "fault-result partition cut_s %.0f resend_buffer %s published_during_cut %.0f "
      "driven_during_cut %.0f last_accept_after_cut_s %.2f lost %.0f replay_missing %.0f "
      "dropped_metric %s resent_metric %s resend_buffer_gauge %s backpressure_waits %s "
      "heal_to_first_chunk_s %s heal_to_catch_up_s %s (within %.0f s)\n",
      absl::ToDoubleSeconds(kCut), resend_buffer ? "yes" : "no", published_during_cut,
      driven_during_cut, absl::ToDoubleSeconds(last_cut_accept - cut), lost, missing_cut,
      has_drop_metric ? absl::StrCat(dropped_total).c_str() : "absent",
      resent && !resent->empty() ? absl::StrCat(SumWithPrefix(*resent, "")).c_str() : "absent",
      resend_steps && !resend_steps->empty() ? absl::StrCat(SumWithPrefix(*resend_steps, "")).c_str()
                                             : "absent",
      backpressure && !backpressure->empty() ? absl::StrCat(SumWithPrefix(*backpressure, "")).c_str()
                                             : "absent",
      seconds_or_never(first_chunk, heal).c_str(), seconds_or_never(caught_up, heal).c_str(),
      absl::ToDoubleSeconds(kCatchUpTimeout));
  std::fflush(stdout);
  RecordProperty("lost_steps", static_cast<int>(lost));
  RecordProperty("published_during_cut", static_cast<int>(published_during_cut));

  learner_.Signal(SIGINT);
  learner_.ReadToEnd(absl::Seconds(30));
  EXPECT_EQ(learner_.Wait(absl::Seconds(30)), 0) << Logs("learner");
  replay_.Signal(SIGINT);
  EXPECT_EQ(replay_.Wait(absl::Seconds(30)), 0) << Logs("replay");
}

}  // namespace
}  // namespace rpl
