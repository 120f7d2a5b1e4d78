#include "bench/fleet_bench.h"

#include <signal.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "bench/child_process.h"
#include "common/dds_loopback.h"
#include "common/find_binary.h"
#include "common/metrics.h"
#include "common/status_macros.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "policy/agent_policy.h"
#include "policy/mlp.h"

namespace rpl::bench {
namespace {

using nlohmann::json;

// CPU seconds (utime + stime) of a live process, from /proc/PID/stat; -1 when unreadable.
double ProcCpuSeconds(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string stat((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t paren = stat.rfind(')');
  if (paren == std::string::npos) return -1.0;
  // After "pid (comm)": field 3 (state) onwards; utime and stime are fields 14 and 15.
  std::vector<std::string> f = absl::StrSplit(stat.substr(paren + 2), ' ', absl::SkipEmpty());
  if (f.size() < 13) return -1.0;
  double utime = 0, stime = 0;
  if (!absl::SimpleAtod(f[11], &utime) || !absl::SimpleAtod(f[12], &stime)) return -1.0;
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

std::string LastLines(const std::string& path, int n) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  const size_t from = lines.size() > static_cast<size_t>(n) ? lines.size() - n : 0;
  return absl::StrJoin(lines.begin() + from, lines.end(), " | ");
}

// A service process: stdout a pipe to us, stderr appended to a log file (its last lines go
// into error messages).
struct Service {
  std::string name, log;
  ChildProcess child;
  std::string metrics_address;
  std::vector<std::string> lines;  // stdout lines seen, but for the per-episode ones

  absl::Status Start(const std::string& binary, const std::string& config) {
    // exec keeps the pid: `child.pid()` is the service itself.
    auto c = ChildProcess::Start(
        {"/bin/sh", "-c", "exec \"$0\" \"$@\" 2>>\"" + log + "\"", binary, "--config", config});
    if (!c.ok()) return c.status();
    child = std::move(*c);
    return absl::OkStatus();
  }
  absl::Status Failed(const std::string& what) const {
    return absl::UnavailableError(absl::StrCat(name, ": ", what, "; stderr: ", LastLines(log, 6)));
  }
  void Keep(const std::string& line) {
    if (line.rfind("episode ", 0) != 0) lines.push_back(line);
  }
  // Reads lines until one starts with `prefix` (returned) or the timeout.
  absl::StatusOr<std::string> WaitForLine(const std::string& prefix, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (true) {
      auto line = child.ReadLine(std::max(absl::Milliseconds(1), deadline - absl::Now()));
      if (!line.ok())
        return Failed(absl::StrCat("no '", prefix, "' line (", line.status().message(), ")"));
      Keep(*line);
      if (line->rfind(prefix, 0) == 0) return *line;
    }
  }
  // Reads what is there now (the actors' per-episode lines must not fill the pipe).
  void Drain() {
    while (true) {
      auto line = child.ReadLine(absl::Milliseconds(1));
      if (!line.ok()) return;
      Keep(*line);
    }
  }
};

std::vector<MetricSample> Scrape(const std::string& address) {
  auto body = HttpGet(address, "/metrics", absl::Seconds(5));
  return body.ok() ? ParseMetrics(*body) : std::vector<MetricSample>{};
}

// The sum of every series named `name`; -1 when there is none.
double SumMetric(const std::vector<MetricSample>& samples, const std::string& name) {
  double sum = 0;
  bool any = false;
  for (const MetricSample& s : samples) {
    if (s.name == name) {
      sum += s.value;
      any = true;
    }
  }
  return any ? sum : -1.0;
}

struct Snapshot {
  absl::Time t;
  std::vector<double> actor_steps, actor_cpu_s;
  double replay_steps = 0, replay_cpu_s = 0;
};

Snapshot Take(std::vector<Service>& actors, Service& replay) {
  Snapshot s;
  s.t = absl::Now();
  for (Service& a : actors) {
    s.actor_steps.push_back(SumMetric(Scrape(a.metrics_address), "rpl_vehicle_steps_total"));
    s.actor_cpu_s.push_back(ProcCpuSeconds(a.child.pid()));
  }
  s.replay_steps = SumMetric(Scrape(replay.metrics_address), "rpl_replay_steps_accepted_total");
  s.replay_cpu_s = ProcCpuSeconds(replay.child.pid());
  return s;
}

// SIGINT, then up to `grace` for the process to exit, then SIGKILL; reaped either way.
int Stop(ChildProcess& c, absl::Duration grace) {
  if (c.pid() < 0) return -1;
  kill(c.pid(), SIGINT);
  const int rc = c.Wait(grace);
  if (rc < 0) c.Kill();
  return rc;
}

}  // namespace

absl::Status FleetBenchOptions::Validate() const {
  if (actors < 1 || actors > 40) {
    return absl::InvalidArgumentError(absl::StrCat("actors (", actors, ") has to be 1..40"));
  }
  if (vehicles_per_actor < 1 || vehicles_per_actor > 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("vehicles per actor (", vehicles_per_actor, ") has to be 1..1024"));
  }
  if (hidden_sizes.empty()) return absl::InvalidArgumentError("hidden sizes: at least one layer");
  for (int64_t h : hidden_sizes) {
    if (h < 1 || h > 4096) {
      return absl::InvalidArgumentError(absl::StrCat("hidden size ", h, " has to be 1..4096"));
    }
  }
  if (chunk_steps < 1 || chunk_steps > 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("chunk_steps (", chunk_steps, ") has to be 1..4096"));
  }
  if (!(seconds > 0) || !(warmup_seconds >= 0)) {
    return absl::InvalidArgumentError("seconds have to be > 0 (warm-up >= 0)");
  }
  if (table_max_size < 1) return absl::InvalidArgumentError("table size has to be >= 1");
  if (domain_id < 0 || domain_id > 229)
    return absl::InvalidArgumentError("domain has to be 0..229");
  return absl::OkStatus();
}

namespace {

// The benchmark's policy: an actor of o.hidden_sizes on `observation`, the residual on.
absl::StatusOr<policy::AgentPolicy> MakeBenchPolicy(const FleetBenchOptions& o,
                                                    policy::ObservationMode observation) {
  policy::AgentPolicy agent;
  agent.kind = policy::AgentKind::kRpl;
  std::vector<int64_t> sizes = {policy::ObservationSize(agent.kind, observation)};
  sizes.insert(sizes.end(), o.hidden_sizes.begin(), o.hidden_sizes.end());
  sizes.push_back(policy::kHeadSize);
  auto mlp = policy::Mlp::Create(sizes, {.seed = o.seed});
  if (!mlp.ok()) return mlp.status();
  agent.actor = std::move(*mlp);
  agent.residual_active = true;
  return agent;
}

// rpl-replay's config in `dir`: no checkpoint, sampling from the first sequence.
std::string WriteReplayConfig(const std::string& dir, int domain, const std::string& topic,
                              int64_t table_max_size, policy::ObservationMode observation) {
  const std::string replay_config = dir + "/replay.yaml";
  std::ofstream(replay_config) << "listen_address: 127.0.0.1:0\n"
                               << "metrics_address: 127.0.0.1:0\n"
                               << "dds: {domain_id: " << domain << ", topic: " << topic << "}\n"
                               << "agent: rpl\n"
                               << "observation: " << policy::ObservationModeName(observation)
                               << "\n"
                               << "sequence_length: 16\n"
                               << "table: {max_size: " << table_max_size << "}\n"
                               << "rate_limiter: {min_size_to_sample: 1, samples_per_insert: 0, "
                                  "error_buffer: 0}\n"
                               << "checkpoint: {path: \"\"}\n";
  return replay_config;
}

// Actor i's config in `dir`: the fleet's variation, noisy FTP-75+HUDDS drives without end.
std::string WriteActorConfig(const std::string& dir, int i, const std::string& id,
                             const FleetBenchOptions& o, const std::string& policy_address,
                             int domain, const std::string& topic,
                             policy::ObservationMode observation) {
  const std::string config = absl::StrCat(dir, "/actor", i, ".yaml");
  std::ofstream(config) << "actor_id: " << id << "\n"
                        << "vehicles: " << o.vehicles_per_actor << "\n"
                        << "agent: rpl\n"
                        << "policy_address: " << policy_address << "\n"
                        << "metrics_address: 127.0.0.1:0\n"
                        << "dds: {domain_id: " << domain << ", topic: " << topic
                        << ", telemetry_topic: " << topic << "_telemetry}\n"
                        << "chunk_steps: " << o.chunk_steps << "\n"
                        << "routes: [ftp75+hudds]\n"
                        << "noise: true\n"
                        << "eval_every_episodes: 0\n"
                        << "max_episodes: 0\n"
                        << "realtime_factor: 0\n"
                        << "seed: " << o.seed << "\n"
                        << "sim:\n"
                        << "  dt_s: 0.2\n"
                        << "  observation: " << policy::ObservationModeName(observation) << "\n"
                        << "  fleet:\n"
                        << "    mass_kg: [8000, 14000]\n"
                        << "    rolling_resistance: [0.012, 0.018]\n"
                        << "    drag_coefficient: [0.7, 0.9]\n";
  return config;
}

// Each actor's metrics address, and every actor on version 1 (every measured step runs the
// residual).
absl::Status WaitUntilDriving(std::vector<Service>& actors) {
  for (Service& a : actors) {
    auto l = a.WaitForLine("metrics on ", absl::Seconds(30));
    if (!l.ok()) return l.status();
    a.metrics_address = l->substr(11);
  }
  for (Service& a : actors) {
    if (auto l = a.WaitForLine("applied policy version 1", absl::Seconds(60)); !l.ok()) {
      return l.status();
    }
  }
  return absl::OkStatus();
}

// The measured window: after the warm-up, o.seconds of driving between two snapshots.
struct Measured {
  Snapshot s0, s1;
  double elapsed_s = 0, steps = 0, actor_cpu_s = 0;
  std::vector<double> per_actor;  // vehicle-steps per second of each actor
};

absl::StatusOr<Measured> Measure(std::vector<Service>& actors, Service& replay,
                                 const FleetBenchOptions& o) {
  auto idle = [&](absl::Duration d) {
    const absl::Time end = absl::Now() + d;
    while (absl::Now() < end) {
      for (Service& a : actors) a.Drain();
      absl::SleepFor(std::min(absl::Milliseconds(50), end - absl::Now()));
    }
  };
  Measured m;
  idle(absl::Seconds(o.warmup_seconds));
  m.s0 = Take(actors, replay);
  idle(absl::Seconds(o.seconds));
  m.s1 = Take(actors, replay);
  m.elapsed_s = absl::ToDoubleSeconds(m.s1.t - m.s0.t);
  for (int i = 0; i < o.actors; ++i) {
    if (m.s0.actor_steps[i] < 0 || m.s1.actor_steps[i] < 0) {
      return actors[i].Failed("its metrics could not be read");
    }
    const double d = m.s1.actor_steps[i] - m.s0.actor_steps[i];
    m.steps += d;
    m.per_actor.push_back(d / m.elapsed_s);
    m.actor_cpu_s += m.s1.actor_cpu_s[i] - m.s0.actor_cpu_s[i];
  }
  if (m.s0.replay_steps < 0 || m.s1.replay_steps < 0) {
    return replay.Failed("its metrics could not be read");
  }
  return m;
}

// What the actors' "final" lines say, per vehicle and in all.
struct FinalLines {
  std::map<std::string, int64_t> experience;  // vehicle -> experience steps written
  int64_t experience_total = 0, vehicle_steps_total = 0;
};

// SIGINT to every actor; reads their final lines and checks their exit.
absl::Status StopActors(std::vector<Service>& actors, FinalLines* f) {
  for (Service& a : actors) kill(a.child.pid(), SIGINT);
  for (Service& a : actors) {
    const absl::Time deadline = absl::Now() + absl::Seconds(30);
    while (absl::Now() < deadline) {
      auto line = a.child.ReadLine(absl::Milliseconds(100));
      if (!line.ok() && absl::IsOutOfRange(line.status())) break;  // exited
      if (line.ok()) a.Keep(*line);
    }
    const int rc = Stop(a.child, absl::Seconds(10));
    if (rc != 0) return a.Failed(absl::StrCat("exit status ", rc, " after SIGINT"));
    for (const std::string& l : a.lines) {
      // "final VEHICLE steps S experience_steps E episodes N"
      std::vector<std::string> w = absl::StrSplit(l, ' ');
      int64_t s = 0, e = 0;
      if (w.size() == 8 && w[0] == "final" && absl::SimpleAtoi(w[3], &s) &&
          absl::SimpleAtoi(w[5], &e)) {
        f->experience[w[1]] = e;
        f->experience_total += e;
        f->vehicle_steps_total += s;
      }
    }
  }
  return absl::OkStatus();
}

// The replay's metrics once it has taken `expected` steps, or once its count has been steady
// for 2 s (30 s at most); *accepted: the steps it took.
std::vector<MetricSample> WaitForReplay(const std::string& metrics_address, int64_t expected,
                                        double* accepted) {
  std::vector<MetricSample> rs;
  double last = -2;
  absl::Time last_change = absl::Now();
  const absl::Time give_up = absl::Now() + absl::Seconds(30);
  while (absl::Now() < give_up) {
    rs = Scrape(metrics_address);
    *accepted = SumMetric(rs, "rpl_replay_vehicle_steps_accepted_total");
    if (*accepted >= expected) break;
    if (*accepted != last) {
      last = *accepted;
      last_change = absl::Now();
    } else if (absl::Now() - last_change > absl::Seconds(2)) {
      break;
    }
    absl::SleepFor(absl::Milliseconds(100));
  }
  return rs;
}

}  // namespace

absl::StatusOr<json> RunFleetBench(const FleetBenchOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  const FleetBenchOptions& o = options;
  auto replay_bin = FindBinary("rpl-replay", "replay", o.bin_dir);
  if (!replay_bin.ok()) return replay_bin.status();
  auto actor_bin = FindBinary("rpl-actor", "actor", o.bin_dir);
  if (!actor_bin.ok()) return actor_bin.status();

  const int domain = o.domain_id > 0 ? o.domain_id : 1 + static_cast<int>(getpid() % 228);
  const std::string topic = absl::StrCat("rpl_bench_fleet_", getpid());
  auto tmp = TempDir::Create("rpl-bench-fleet");
  if (!tmp.ok()) return tmp.status();
  std::string dds_config = o.dds_config;
  if (dds_config.empty()) {
    dds_config = tmp->path() + "/cyclonedds.xml";
    std::ofstream(dds_config) << rpl::kLoopbackDdsConfig;
  }
  setenv("CYCLONEDDS_URI", dds_config.c_str(), 1);  // for every child

  // The policy: the paper's actor size by default, residual on, on the default sim config's
  // state (eco_assist), which the replay service and the actors are told too.
  const policy::ObservationMode observation = policy::ObservationMode::kEcoAssist;
  auto made = MakeBenchPolicy(o, observation);
  if (!made.ok()) return made.status();
  policy::AgentPolicy agent = *std::move(made);
  auto store = learner::PolicyStore::Open({});
  if (!store.ok()) return store.status();
  auto v1 = (*store)->Publish(agent);
  if (!v1.ok()) return v1.status();
  auto server = learner::PolicyServer::Start(store->get(), {});
  if (!server.ok()) return server.status();

  // The replay service.
  Service replay{.name = "rpl-replay", .log = tmp->path() + "/replay.err"};
  const std::string replay_config =
      WriteReplayConfig(tmp->path(), domain, topic, o.table_max_size, observation);
  if (absl::Status s = replay.Start(*replay_bin, replay_config); !s.ok()) return s;
  if (auto l = replay.WaitForLine("metrics on ", absl::Seconds(30)); l.ok()) {
    replay.metrics_address = l->substr(11);
  } else {
    return l.status();
  }

  // The actors.
  std::vector<Service> actors(o.actors);
  std::vector<std::string> actor_ids;
  for (int i = 0; i < o.actors; ++i) {
    Service& a = actors[i];
    a.name = absl::StrCat("rpl-actor ", i);
    a.log = absl::StrCat(tmp->path(), "/actor", i, ".err");
    actor_ids.push_back(absl::StrCat("b", i));
    const std::string config = WriteActorConfig(tmp->path(), i, actor_ids.back(), o,
                                                (*server)->address(), domain, topic, observation);
    if (absl::Status s = a.Start(*actor_bin, config); !s.ok()) return s;
  }
  RETURN_IF_ERROR(WaitUntilDriving(actors));

  ASSIGN_OR_RETURN(const Measured m, Measure(actors, replay, o));
  const double elapsed = m.elapsed_s, steps = m.steps, actor_cpu = m.actor_cpu_s;
  const std::vector<double>& per_actor = m.per_actor;
  const Snapshot& s0 = m.s0;
  const Snapshot& s1 = m.s1;

  // Stop the actors: they flush and print their final lines.
  FinalLines finals;
  if (absl::Status s = StopActors(actors, &finals); !s.ok()) return s;
  const std::map<std::string, int64_t>& experience = finals.experience;
  const int64_t experience_total = finals.experience_total;
  const int64_t vehicle_steps_total = finals.vehicle_steps_total;
  if (experience.size() != static_cast<size_t>(o.actors) * o.vehicles_per_actor) {
    return absl::InternalError(absl::StrCat("final lines of ", experience.size(), " vehicles, ",
                                            o.actors * o.vehicles_per_actor, " expected"));
  }
  // Wait for the replay to take what was acknowledged (steady for 2 s, or all of it).
  double accepted = -1;
  const std::vector<MetricSample> rs =
      WaitForReplay(replay.metrics_address, experience_total, &accepted);
  int64_t lost = 0;
  for (const auto& [vehicle, e] : experience) {
    const double got =
        FindMetric(rs, "rpl_replay_vehicle_steps_accepted_total", {{"vehicle", vehicle}})
            .value_or(0.0);
    lost += std::max<int64_t>(0, e - static_cast<int64_t>(got));
  }
  const double missing = SumMetric(rs, "rpl_replay_missing_steps_total");
  const double duplicate = SumMetric(rs, "rpl_replay_duplicate_steps_total");
  const int replay_rc = Stop(replay.child, absl::Seconds(20));
  (*server)->Shutdown();

  const int vehicles = o.actors * o.vehicles_per_actor;
  return json{{"benchmark", "fleet"},
              {"actors", o.actors},
              {"vehicles_per_actor", o.vehicles_per_actor},
              {"vehicles", vehicles},
              {"actor_hidden_sizes", o.hidden_sizes},
              {"actor_parameters", agent.actor.num_parameters()},
              {"chunk_steps", o.chunk_steps},
              {"seconds", elapsed},
              {"warmup_seconds", o.warmup_seconds},
              {"vehicle_steps_per_s", steps / elapsed},
              {"vehicle_steps_per_s_per_actor", per_actor},
              {"ingest_transitions_per_s", (s1.replay_steps - s0.replay_steps) / elapsed},
              {"actor_cpu_cores", actor_cpu / elapsed},
              {"replay_cpu_cores", (s1.replay_cpu_s - s0.replay_cpu_s) / elapsed},
              {"actor_cpu_us_per_vehicle_step", steps > 0 ? 1e6 * actor_cpu / steps : 0.0},
              {"vehicle_steps", vehicle_steps_total},
              {"experience_steps", experience_total},
              {"replay_steps_accepted", static_cast<int64_t>(std::max(0.0, accepted))},
              {"lost_steps", lost},
              {"missing_steps", static_cast<int64_t>(missing)},
              {"duplicate_steps", static_cast<int64_t>(duplicate)},
              {"replay_exit_status", replay_rc},
              {"dds_domain", domain},
              {"dds_config", o.dds_config.empty() ? "loopback" : o.dds_config},
              {"cores", std::thread::hardware_concurrency()}};
}

}  // namespace rpl::bench
