#include "cli/fleet.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "cli/dashboard_server.h"
#include "common/dds_loopback.h"
#include "common/dev_certs.h"
#include "common/find_binary.h"
#include "common/logged_process.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "common/status_macros.h"
#include "yaml-cpp/yaml.h"

namespace rpl::cli {
namespace {

namespace fs = std::filesystem;

// The fleet config: every top-level key and the keys of each section that the fleet sets.
struct FleetConfig {
  std::string out_dir = "runs/fleet";
  std::string agent = "rpl";
  // The agents' state (SimConfig::observation), for every component: the replay's
  // observation, the learner's and the actors' sim.observation.
  std::string observation = "eco_assist";
  int domain_id = 0;
  YAML::Node replay = YAML::Node(YAML::NodeType::Map);
  YAML::Node learner = YAML::Node(YAML::NodeType::Map);
  YAML::Node actor = YAML::Node(YAML::NodeType::Map);
  bool prometheus = false;
  std::string prometheus_address = "127.0.0.1:9090";
};

std::string Where(const std::string& file, const YAML::Node& node, const std::string& key) {
  return node.Mark().line >= 0 ? absl::StrCat(file, ":", node.Mark().line + 1, ": ", key)
                               : absl::StrCat(file, ": ", key);
}

absl::StatusOr<FleetConfig> LoadFleetConfig(const std::string& path) {
  FleetConfig c;
  if (path.empty()) return c;
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  if (root.IsNull()) return c;
  if (!root.IsMap()) return absl::InvalidArgumentError(absl::StrCat(path, ": not a mapping"));
  // Keys of each section that the fleet sets itself.
  const std::map<std::string, std::set<std::string>> reserved = {
      {"replay", {"listen_address", "metrics_address", "agent", "observation", "tls"}},
      {"learner",
       {"replay_address", "listen_address", "metrics_address", "out_dir", "agent", "tls", "fleet"}},
      {"actor", {"actor_id", "vehicles", "policy_address", "metrics_address", "agent", "tls"}},
  };
  try {
    for (const auto& kv : root) {
      const std::string key = kv.first.as<std::string>();
      const YAML::Node& v = kv.second;
      if (key == "out_dir") {
        c.out_dir = v.as<std::string>();
      } else if (key == "agent") {
        c.agent = v.as<std::string>();
        if (c.agent != "rpl" && c.agent != "rl") {
          return absl::InvalidArgumentError(
              absl::StrCat(Where(path, v, key), ": '", c.agent, "' is neither rpl nor rl"));
        }
      } else if (key == "observation") {
        c.observation = v.as<std::string>();
        if (c.observation != "eco_assist" && c.observation != "paper") {
          return absl::InvalidArgumentError(absl::StrCat(Where(path, v, key), ": '", c.observation,
                                                         "' is neither eco_assist nor paper"));
        }
      } else if (key == "dds") {
        for (const auto& d : v) {
          const std::string k = d.first.as<std::string>();
          if (k != "domain_id") {
            return absl::InvalidArgumentError(
                absl::StrCat(Where(path, d.first, "dds." + k), ": unknown key"));
          }
          c.domain_id = d.second.as<int>();
          if (c.domain_id < 0 || c.domain_id > 230) {
            return absl::InvalidArgumentError(absl::StrCat(
                Where(path, d.second, "dds.domain_id"), ": ", c.domain_id, " is outside 0..230"));
          }
        }
      } else if (key == "prometheus") {
        for (const auto& p : v) {
          const std::string k = p.first.as<std::string>();
          if (k == "enabled") {
            c.prometheus = p.second.as<bool>();
          } else if (k == "listen_address") {
            c.prometheus_address = p.second.as<std::string>();
          } else {
            return absl::InvalidArgumentError(
                absl::StrCat(Where(path, p.first, "prometheus." + k), ": unknown key"));
          }
        }
      } else if (reserved.count(key)) {
        if (!v.IsMap() && !v.IsNull()) {
          return absl::InvalidArgumentError(
              absl::StrCat(Where(path, v, key), ": expected a mapping"));
        }
        if (v.IsMap()) {
          for (const auto& s : v) {
            const std::string k = s.first.as<std::string>();
            if (reserved.at(key).count(k)) {
              return absl::InvalidArgumentError(absl::StrCat(Where(path, s.first, key + "." + k),
                                                             ": is set by the fleet; remove it"));
            }
            // The learner's and the actors' sim section: its observation is the fleet's.
            if (k == "sim" && key != "replay") {
              if (!s.second.IsMap() && !s.second.IsNull()) {
                return absl::InvalidArgumentError(
                    absl::StrCat(Where(path, s.second, key + ".sim"), ": expected a mapping"));
              }
              for (const auto& f : s.second) {
                if (f.first.as<std::string>() == "observation") {
                  return absl::InvalidArgumentError(
                      absl::StrCat(Where(path, f.first, key + ".sim.observation"),
                                   ": is set by the fleet (its top-level observation); remove it"));
                }
              }
            }
          }
        }
        YAML::Node copy = v.IsMap() ? YAML::Clone(v) : YAML::Node(YAML::NodeType::Map);
        (key == "replay" ? c.replay : key == "learner" ? c.learner : c.actor) = copy;
      } else {
        return absl::InvalidArgumentError(absl::StrCat(Where(path, kv.first, key),
                                                       ": unknown key (known: out_dir, agent, "
                                                       "observation, dds, replay, learner, actor, "
                                                       "prometheus)"));
      }
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  return c;
}

absl::Status WriteYaml(const YAML::Node& node, const fs::path& path, const std::string& header) {
  YAML::Emitter e;
  e << node;
  std::ofstream out(path, std::ios::trunc);
  out << header << e.c_str() << "\n";
  if (!out) return absl::UnavailableError(absl::StrCat(path.string(), ": cannot write"));
  return absl::OkStatus();
}

// Reads every process's metrics and prints one progress line.
struct Endpoints {
  std::string replay_metrics, learner_metrics;
  std::vector<std::string> actor_metrics;
};

std::vector<MetricSample> Scrape(const std::string& address) {
  auto body = HttpGet(address, "/metrics", absl::Seconds(2));
  return body.ok() ? ParseMetrics(*body) : std::vector<MetricSample>{};
}

// Every process's metrics, read at about the same time.
struct FleetSamples {
  std::vector<MetricSample> learner, replay;
  std::vector<std::vector<MetricSample>> actors;
};

FleetSamples ScrapeAll(const Endpoints& e) {
  FleetSamples f;
  f.learner = Scrape(e.learner_metrics);
  f.replay = Scrape(e.replay_metrics);
  for (const std::string& a : e.actor_metrics) f.actors.push_back(Scrape(a));
  return f;
}

std::string ProgressLine(const FleetSamples& f, absl::Duration elapsed) {
  const auto& learner = f.learner;
  const auto& replay = f.replay;
  double train_mpg = 0, eval_mpg = 0, steps_per_s = 0;
  int n_train = 0, n_eval = 0, vehicles = 0;
  double min_version = HUGE_VAL, max_version = -HUGE_VAL;
  for (const auto& actor : f.actors) {
    for (const MetricSample& s : actor) {
      if (s.name == "rpl_vehicle_cycle_mpg" && s.value > 0) {
        if (s.labels.count("kind") && s.labels.at("kind") == "eval") {
          eval_mpg += s.value;
          ++n_eval;
        } else {
          train_mpg += s.value;
          ++n_train;
        }
      } else if (s.name == "rpl_vehicle_policy_version") {
        ++vehicles;
        min_version = std::min(min_version, s.value);
        max_version = std::max(max_version, s.value);
      } else if (s.name == "rpl_actor_steps_per_second") {
        steps_per_s += s.value;
      }
    }
  }
  auto get = [](const std::vector<MetricSample>& m, const char* name) {
    return FindMetric(m, name).value_or(std::nan(""));
  };
  double rejects = 0;
  for (const MetricSample& s : replay) {
    if (s.name == "rpl_replay_rejects_total") rejects += s.value;
  }
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "[%6.0f s] learner: %.0f updates, version %.0f, critic loss %.4g, residual %s | "
                "replay: %.0f sequences, %.0f steps in, %.0f rejected | %d vehicles: %.0f "
                "steps/s, versions %.0f..%.0f, MPG train %s eval %s",
                absl::ToDoubleSeconds(elapsed), get(learner, "rpl_learner_updates_total"),
                get(learner, "rpl_learner_policy_version"), get(learner, "rpl_learner_critic_loss"),
                get(learner, "rpl_learner_residual_active") > 0 ? "on" : "off",
                get(replay, "rpl_replay_size_sequences"),
                get(replay, "rpl_replay_steps_accepted_total"), rejects, vehicles, steps_per_s,
                vehicles ? min_version : 0.0, vehicles ? max_version : 0.0,
                n_train ? absl::StrFormat("%.3f", train_mpg / n_train).c_str() : "-",
                n_eval ? absl::StrFormat("%.3f", eval_mpg / n_eval).c_str() : "-");
  return buf;
}

// The dashboard's learning curve: a point every 2 s, at most this many (then thinned).
constexpr absl::Duration kCurvePeriod = absl::Seconds(2);
constexpr size_t kMaxCurvePoints = 2000;

}  // namespace

absl::Status RunFleet(const FleetOptions& options) {
  if (options.actors < 1 || options.actors > 40) {
    return absl::InvalidArgumentError(
        absl::StrCat("--actors (", options.actors, ") must be 1..40"));
  }
  if (options.vehicles_per_actor < 1 || options.vehicles_per_actor > 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("--vehicles-per-actor (", options.vehicles_per_actor, ") must be 1..4096"));
  }
  ASSIGN_OR_RETURN(FleetConfig config, LoadFleetConfig(options.config_path));
  // Absolute: the configs written below name files under it, and each process resolves a
  // relative path against its config file's directory (tls) or its working directory.
  const fs::path out =
      fs::absolute(options.out_dir.empty() ? fs::path(config.out_dir) : fs::path(options.out_dir))
          .lexically_normal();
  const bool with_prometheus = options.prometheus || config.prometheus;
  ASSIGN_OR_RETURN(std::string replay_bin, FindBinary("rpl-replay", "replay", options.bin_dir));
  ASSIGN_OR_RETURN(std::string learner_bin, FindBinary("rpl-learner", "learner", options.bin_dir));
  ASSIGN_OR_RETURN(std::string actor_bin, FindBinary("rpl-actor", "actor", options.bin_dir));
  std::string prometheus_bin = "/usr/bin/prometheus";
  if (with_prometheus && access(prometheus_bin.c_str(), X_OK) != 0) {
    return absl::NotFoundError(
        "prometheus: /usr/bin/prometheus not found (apt-get install prometheus)");
  }
  std::error_code ec;
  for (const char* sub : {"config", "logs", "replay", "learner", "prometheus"}) {
    fs::create_directories(out / sub, ec);
    if (ec) {
      return absl::InvalidArgumentError(
          absl::StrCat((out / sub).string(), ": cannot create: ", ec.message()));
    }
  }

  // DDS on loopback (no multicast, peers on 127.0.0.1, room for 50 participants), unless the
  // caller points CYCLONEDDS_URI somewhere.
  if (std::getenv("CYCLONEDDS_URI") == nullptr) {
    const fs::path dds = out / "config" / "cyclonedds.xml";
    std::ofstream(dds) << kLoopbackDdsConfig;
    setenv("CYCLONEDDS_URI", absl::StrCat("file://", fs::absolute(dds).string()).c_str(), 1);
  }

  // Block the stop signals; the main loop waits for them (children get the default back).
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  sigset_t old;
  pthread_sigmask(SIG_BLOCK, &stop, &old);
  signal(SIGINT, SIG_DFL);
  signal(SIGTERM, SIG_DFL);

  const std::string header =
      "# Written by rpl fleet up; the fleet sets the addresses, ids and domain.\n";
  std::vector<std::unique_ptr<LoggedProcess>> actors;
  std::unique_ptr<LoggedProcess> replay, learner, prometheus;
  Endpoints endpoints;
  // Stops what is running in the order that loses nothing; the processes that did not exit 0.
  auto stop_all = [&]() {
    std::vector<std::string> unclean;
    auto stop = [&](LoggedProcess* p, int sig, absl::Duration timeout) {
      if (p != nullptr && p->Stop(sig, timeout) != 0) {
        unclean.push_back(absl::StrCat(p->name(), " (", p->DescribeExit(), ")"));
      }
    };
    for (auto& a : actors) stop(a.get(), SIGINT, absl::Seconds(30));
    stop(learner.get(), SIGINT, absl::Seconds(60));
    stop(replay.get(), SIGINT, absl::Seconds(60));
    if (prometheus) prometheus->Stop(SIGTERM, absl::Seconds(10));
    return unclean;
  };
  auto fail = [&](absl::Status s) {
    stop_all();
    pthread_sigmask(SIG_SETMASK, &old, nullptr);
    return s;
  };

  // Transport security: a dev-mode fleet CA and certificates under OUT/certs (made afresh each
  // run), or plaintext with --insecure.
  const fs::path certs_dir = out / "certs";
  auto tls_node = [&](const std::string& name) {
    YAML::Node n(YAML::NodeType::Map);
    if (options.insecure) {
      n["insecure"] = true;
    } else {
      n["ca"] = (certs_dir / "ca.crt").string();
      n["cert"] = (certs_dir / (name + ".crt")).string();
      n["key"] = (certs_dir / (name + ".key")).string();
    }
    return n;
  };
  if (!options.insecure) {
    DevCertsOptions co;
    co.out_dir = certs_dir.string();
    co.fleet = options.fleet;
    for (int i = 0; i < options.actors; ++i) co.actor_ids.push_back(absl::StrCat("a", i));
    co.overwrite = true;
    if (auto s = WriteDevCerts(co); !s.ok()) {
      return fail(absl::Status(s.code(), absl::StrCat("certificates: ", s.message())));
    }
    std::printf("rpl fleet: mutual TLS, fleet %s, certificates in %s\n", options.fleet.c_str(),
                certs_dir.string().c_str());
  } else {
    std::printf("rpl fleet: plaintext gRPC (--insecure)\n");
  }

  // Replay.
  YAML::Node rc = config.replay;
  rc["tls"] = tls_node("server");
  rc["listen_address"] = "127.0.0.1:0";
  rc["metrics_address"] = "127.0.0.1:0";
  rc["agent"] = config.agent;
  rc["observation"] = config.observation;
  rc["dds"]["domain_id"] = config.domain_id;
  if (!rc["checkpoint"] || !rc["checkpoint"]["path"]) {
    rc["checkpoint"]["path"] = (out / "replay" / "table.ckpt").string();
  }
  // Durable by default, as the deployments run it (docs/reliability.md): the write-ahead log
  // and snapshots under OUT/replay/data unless the fleet config's replay section names a dir.
  if (!rc["durability"] || !rc["durability"]["dir"]) {
    rc["durability"]["dir"] = (out / "replay" / "data").string();
  }
  if (auto s = WriteYaml(rc, out / "config" / "replay.yaml", header); !s.ok()) return fail(s);
  replay = std::make_unique<LoggedProcess>("replay", out / "logs");
  if (auto s = replay->Spawn({replay_bin, "--config", (out / "config" / "replay.yaml").string()});
      !s.ok()) {
    return fail(s);
  }
  auto replay_address = replay->WaitForLine("listening on ", absl::Seconds(60));
  if (!replay_address.ok()) return fail(replay_address.status());
  auto replay_metrics = replay->WaitForLine("metrics on ", absl::Seconds(10));
  if (!replay_metrics.ok()) return fail(replay_metrics.status());
  endpoints.replay_metrics = *replay_metrics;
  std::printf("rpl fleet: replay on %s (metrics %s)\n", replay_address->c_str(),
              replay_metrics->c_str());

  // The policy signing key: out/keys/ (made on the first run, reused after), unless the config
  // names its own or signing is off.
  std::string public_key_path;
  if (options.sign && !config.learner["signing_key_path"]) {
    const fs::path keys = out / "keys";
    const fs::path priv = keys / kPrivateKeyFileName;
    std::error_code ec;
    if (!fs::exists(priv, ec)) {
      auto key = WriteNewKeyPair(keys.string());
      if (!key.ok()) return fail(key.status());
      std::printf("rpl fleet: new policy signing key %s in %s\n", key->key_id().c_str(),
                  keys.c_str());
    }
    auto key = SigningKey::Load(priv.string());
    if (!key.ok()) return fail(key.status());
    public_key_path = (keys / kPublicKeyFileName).string();
    auto pub = VerifyingKey::Load(public_key_path);
    if (!pub.ok() || pub->key_id() != key->key_id()) {
      // A missing or stale public half: write it again from the private key.
      if (auto s = key->public_key().Save(public_key_path); !s.ok()) return fail(s);
    }
    config.learner["signing_key_path"] = priv.string();
    std::printf("rpl fleet: versions signed with key %s\n", key->key_id().c_str());
  }

  // Learner.
  YAML::Node lc = config.learner;
  lc["replay_address"] = *replay_address;
  lc["listen_address"] = "127.0.0.1:0";
  lc["metrics_address"] = "127.0.0.1:0";
  lc["out_dir"] = (out / "learner").string();
  lc["agent"] = config.agent;
  if (!lc["sim"] || lc["sim"].IsNull()) lc["sim"] = YAML::Node(YAML::NodeType::Map);
  lc["sim"]["observation"] = config.observation;
  lc["tls"] = tls_node("server");
  if (!options.insecure) {
    lc["tls"]["client_cert"] = (certs_dir / "learner.crt").string();
    lc["tls"]["client_key"] = (certs_dir / "learner.key").string();
    lc["fleet"] = options.fleet;
  }
  if (auto s = WriteYaml(lc, out / "config" / "learner.yaml", header); !s.ok()) return fail(s);
  learner = std::make_unique<LoggedProcess>("learner", out / "logs");
  if (auto s =
          learner->Spawn({learner_bin, "--config", (out / "config" / "learner.yaml").string()});
      !s.ok()) {
    return fail(s);
  }
  auto policy_address = learner->WaitForLine("listening on ", absl::Seconds(120));
  if (!policy_address.ok()) return fail(policy_address.status());
  auto learner_metrics = learner->WaitForLine("metrics on ", absl::Seconds(10));
  if (!learner_metrics.ok()) return fail(learner_metrics.status());
  endpoints.learner_metrics = *learner_metrics;
  std::printf("rpl fleet: learner policy API on %s (metrics %s)\n", policy_address->c_str(),
              learner_metrics->c_str());

  // Actors.
  for (int i = 0; i < options.actors; ++i) {
    const std::string id = absl::StrCat("a", i);
    YAML::Node ac = YAML::Clone(config.actor);
    ac["actor_id"] = id;
    ac["vehicles"] = options.vehicles_per_actor;
    ac["policy_address"] = *policy_address;
    ac["metrics_address"] = "127.0.0.1:0";
    ac["agent"] = config.agent;
    if (!ac["sim"] || ac["sim"].IsNull()) ac["sim"] = YAML::Node(YAML::NodeType::Map);
    ac["sim"]["observation"] = config.observation;
    ac["tls"] = tls_node("actor-" + id);
    ac["dds"]["domain_id"] = config.domain_id;
    // Each actor keeps the last policy version it applied (actor.h state_dir) in its own
    // directory: OUT/actors/<id>, or <actor.state_dir>/<id> when the fleet config names one.
    const YAML::Node base = config.actor["state_dir"];
    ac["state_dir"] =
        (fs::absolute(base && base.IsScalar() ? fs::path(base.Scalar()) : out / "actors") / id)
            .string();
    if (!public_key_path.empty() && !ac["policy_public_keys"]) {
      ac["policy_public_keys"].push_back(public_key_path);
    }
    const fs::path path = out / "config" / ("actor-" + id + ".yaml");
    if (auto s = WriteYaml(ac, path, header); !s.ok()) return fail(s);
    actors.push_back(std::make_unique<LoggedProcess>("actor-" + id, out / "logs"));
    if (auto s = actors.back()->Spawn({actor_bin, "--config", path.string()}); !s.ok()) {
      return fail(s);
    }
  }
  for (auto& a : actors) {
    auto m = a->WaitForLine("metrics on ", absl::Seconds(60));
    if (!m.ok()) return fail(m.status());
    endpoints.actor_metrics.push_back(*m);
  }
  std::printf("rpl fleet: %d actors x %d vehicles (metrics %s)\n", options.actors,
              options.vehicles_per_actor, absl::StrJoin(endpoints.actor_metrics, ", ").c_str());

  // Prometheus.
  if (with_prometheus) {
    std::ostringstream cfg;
    cfg << "global:\n  scrape_interval: 5s\nscrape_configs:\n"
        << "  - job_name: rpl-replay\n    static_configs:\n      - targets: ['"
        << endpoints.replay_metrics << "']\n"
        << "  - job_name: rpl-learner\n    static_configs:\n      - targets: ['"
        << endpoints.learner_metrics << "']\n"
        << "  - job_name: rpl-actor\n    static_configs:\n";
    for (size_t i = 0; i < endpoints.actor_metrics.size(); ++i) {
      cfg << "      - targets: ['" << endpoints.actor_metrics[i] << "']\n        labels: {actor: a"
          << i << "}\n";
    }
    std::ofstream(out / "config" / "prometheus.yml") << cfg.str();
    prometheus = std::make_unique<LoggedProcess>("prometheus", out / "logs");
    if (auto s = prometheus->Spawn({prometheus_bin,
                                    "--config.file=" + (out / "config" / "prometheus.yml").string(),
                                    "--storage.tsdb.path=" + (out / "prometheus").string(),
                                    "--web.listen-address=" + config.prometheus_address});
        !s.ok()) {
      return fail(s);
    }
    const absl::Time deadline = absl::Now() + absl::Seconds(30);
    while (!HttpGet(config.prometheus_address, "/-/ready", absl::Seconds(1)).ok()) {
      if (!prometheus->Alive() || absl::Now() > deadline) {
        return fail(absl::UnavailableError(absl::StrCat(
            "prometheus did not start on ", config.prometheus_address, "; see ",
            prometheus->err_path(), ": ", LoggedProcess::LastLines(prometheus->err_path(), 3))));
      }
      absl::SleepFor(absl::Milliseconds(200));
    }
    std::printf("rpl fleet: prometheus on http://%s\n", config.prometheus_address.c_str());
  }

  // The web dashboard: the page, and /api/fleet from a fresh scrape of every process plus the
  // learning curve the main loop keeps.
  std::mutex history_mu;
  std::vector<CurvePoint> history;
  const absl::Time start = absl::Now();
  std::unique_ptr<DashboardServer> dashboard;
  if (options.dashboard_address != "off") {
    auto server = DashboardServer::Start(options.dashboard_address, [&](const std::string& path) {
      if (path == "/" || path == "/index.html") {
        return HttpResponse{200, "text/html; charset=utf-8", DashboardPage()};
      }
      if (path == "/api/fleet") {
        const FleetSamples now = ScrapeAll(endpoints);
        std::vector<CurvePoint> h;
        {
          std::lock_guard<std::mutex> lock(history_mu);
          h = history;
        }
        return HttpResponse{200, "application/json",
                            FleetApiJson(now.learner, now.replay, now.actors, h,
                                         absl::ToDoubleSeconds(absl::Now() - start))};
      }
      return HttpResponse{404, "text/plain; charset=utf-8", "not found\n"};
    });
    if (!server.ok()) return fail(server.status());
    dashboard = std::move(*server);
    std::printf("rpl fleet: dashboard on http://%s/\n", dashboard->address().c_str());
  }
  // One point of the learning curve: mean eval MPG over the vehicles, the learner's version.
  auto record_curve = [&] {
    const FleetSamples now = ScrapeAll(endpoints);
    const CurvePoint p{
        absl::ToDoubleSeconds(absl::Now() - start), MeanEvalMpg(now.actors),
        FindMetric(now.learner, "rpl_learner_policy_version").value_or(std::nan(""))};
    std::lock_guard<std::mutex> lock(history_mu);
    history.push_back(p);
    if (history.size() > kMaxCurvePoints) {  // keep the whole span at half the resolution
      std::vector<CurvePoint> thinned;
      for (size_t i = 0; i < history.size(); i += 2) thinned.push_back(history[i]);
      if (thinned.back().elapsed_s != history.back().elapsed_s) thinned.push_back(history.back());
      history.swap(thinned);
    }
  };

  {
    std::ofstream f(out / "fleet.json", std::ios::trunc);
    f << "{\"replay\":{\"address\":\"" << *replay_address << "\",\"metrics\":\""
      << endpoints.replay_metrics << "\"},\"learner\":{\"address\":\"" << *policy_address
      << "\",\"metrics\":\"" << endpoints.learner_metrics << "\"},";
    if (!options.insecure) {
      f << "\"tls\":{\"fleet\":\"" << options.fleet << "\",\"ca\":\""
        << (certs_dir / "ca.crt").string() << "\",\"cert\":\""
        << (certs_dir / "operator.crt").string() << "\",\"key\":\""
        << (certs_dir / "operator.key").string() << "\"},";
    }
    f << "\"actors\":[";
    for (size_t i = 0; i < endpoints.actor_metrics.size(); ++i) {
      f << (i ? "," : "") << "{\"id\":\"a" << i << "\",\"metrics\":\"" << endpoints.actor_metrics[i]
        << "\",\"vehicles\":" << options.vehicles_per_actor << "}";
    }
    f << "],\"prometheus\":\"" << (with_prometheus ? config.prometheus_address : "")
      << "\",\"dashboard\":\"" << (dashboard ? "http://" + dashboard->address() + "/" : "")
      << "\"}\n";
  }
  std::printf("rpl fleet: running; Ctrl-C stops every process (addresses in %s)\n",
              (out / "fleet.json").string().c_str());
  std::fflush(stdout);

  const absl::Time end =
      options.duration_s > 0 ? start + absl::Seconds(options.duration_s) : absl::InfiniteFuture();
  absl::Time next_progress = start + absl::Seconds(options.progress_period_s);
  absl::Time next_curve = start;
  absl::Status result = absl::OkStatus();
  while (true) {
    const absl::Time now = absl::Now();
    if (now >= end) break;
    const absl::Time wake =
        std::min({end, next_progress, next_curve, now + absl::Milliseconds(500)});
    const timespec ts = absl::ToTimespec(std::max(absl::ZeroDuration(), wake - now));
    const int sig = sigtimedwait(&stop, nullptr, &ts);
    if (sig == SIGINT || sig == SIGTERM) {
      std::printf("rpl fleet: %s, stopping actors, learner, replay%s\n",
                  sig == SIGINT ? "SIGINT" : "SIGTERM", prometheus ? ", prometheus" : "");
      break;
    }
    // An actor that finished its drives (max_episodes) exits 0; once all have, the fleet
    // stops. Any other exit is an error.
    std::vector<LoggedProcess*> all = {replay.get(), learner.get()};
    for (auto& a : actors) all.push_back(a.get());
    if (prometheus) all.push_back(prometheus.get());
    int finished_actors = 0;
    for (LoggedProcess* p : all) {
      if (p->Alive()) continue;
      if (p->ExitCode() == 0 && p->name().rfind("actor-", 0) == 0) {
        ++finished_actors;
        continue;
      }
      result = absl::AbortedError(absl::StrCat(p->name(), " exited (", p->DescribeExit(), "); see ",
                                               p->err_path(), ": ",
                                               LoggedProcess::LastLines(p->err_path(), 5)));
      break;
    }
    if (!result.ok()) break;
    if (finished_actors == static_cast<int>(actors.size())) {
      std::printf("rpl fleet: every actor finished its drives, stopping\n");
      break;
    }
    if (dashboard && absl::Now() >= next_curve) {
      record_curve();
      next_curve += kCurvePeriod;
    }
    if (absl::Now() >= next_progress) {
      std::printf("%s\n", ProgressLine(ScrapeAll(endpoints), absl::Now() - start).c_str());
      std::fflush(stdout);
      next_progress += absl::Seconds(options.progress_period_s);
    }
  }
  // The last figures before the stop (unless just printed), then the orderly stop.
  if (absl::Now() - (next_progress - absl::Seconds(options.progress_period_s)) > absl::Seconds(1)) {
    std::printf("%s\n", ProgressLine(ScrapeAll(endpoints), absl::Now() - start).c_str());
  }
  std::fflush(stdout);
  if (dashboard) dashboard->Stop();
  const std::vector<std::string> unclean = stop_all();
  pthread_sigmask(SIG_SETMASK, &old, nullptr);
  if (!result.ok()) return result;
  if (!unclean.empty()) {
    return absl::InternalError(absl::StrCat("did not stop cleanly: ", absl::StrJoin(unclean, ", "),
                                            "; logs in ", (out / "logs").string()));
  }
  std::printf("rpl fleet: stopped; checkpoints in %s and %s\n", (out / "learner").string().c_str(),
              (out / "replay").string().c_str());
  return absl::OkStatus();
}

}  // namespace rpl::cli
