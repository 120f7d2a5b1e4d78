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
#include "cli/fleet_config.h"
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

// One `rpl fleet up`: its processes in start-up order, each Start* step writing a component's
// config and starting it; an error stops what runs (StopAll) and is returned.
class FleetLauncher {
 public:
  FleetLauncher(const FleetOptions& options, FleetConfig config, fs::path out)
      : options_(options),
        config_(std::move(config)),
        out_(std::move(out)),
        certs_dir_(out_ / "certs"),
        with_prometheus_(options.prometheus || config_.prometheus) {}
  ~FleetLauncher() { StopAll(); }

  absl::Status Run();

 private:
  absl::Status Prepare();
  absl::Status WriteCertificates();
  YAML::Node TlsNode(const std::string& name) const;
  // Writes OUT/config/NAME.yaml, starts `binary` on it into *process and reads the addresses
  // it announces (gRPC within `listen_timeout`, then metrics).
  absl::Status StartService(const std::string& name, const std::string& binary,
                            const YAML::Node& config, absl::Duration listen_timeout,
                            std::unique_ptr<LoggedProcess>* process, std::string* address,
                            std::string* metrics);
  absl::Status StartReplay();
  absl::Status PrepareSigningKey();
  absl::Status StartLearner();
  absl::Status StartActors();
  absl::Status StartPrometheus();
  absl::Status StartDashboard();
  void RecordCurve();
  void WriteFleetJson() const;
  // Until the duration ends, a stop signal, or a process that exits; the error of an exit.
  absl::Status Supervise();
  // Stops what runs in the order that loses nothing; the processes that did not exit 0.
  std::vector<std::string> StopAll();

  const FleetOptions& options_;
  FleetConfig config_;
  const fs::path out_, certs_dir_;
  const bool with_prometheus_;
  const std::string header_ =
      "# Written by rpl fleet up; the fleet sets the addresses, ids and domain.\n";
  std::string replay_bin_, learner_bin_, actor_bin_, prometheus_bin_ = "/usr/bin/prometheus";
  sigset_t stop_signals_;
  std::vector<std::unique_ptr<LoggedProcess>> actors_;
  std::unique_ptr<LoggedProcess> replay_, learner_, prometheus_;
  Endpoints endpoints_;
  std::string replay_address_, policy_address_, public_key_path_;
  const absl::Time start_ = absl::Now();
  std::mutex history_mu_;
  std::vector<CurvePoint> history_;  // guarded by history_mu_ (the dashboard's thread reads it)
  std::unique_ptr<DashboardServer> dashboard_;
};

absl::Status FleetLauncher::Prepare() {
  ASSIGN_OR_RETURN(replay_bin_, FindBinary("rpl-replay", "replay", options_.bin_dir));
  ASSIGN_OR_RETURN(learner_bin_, FindBinary("rpl-learner", "learner", options_.bin_dir));
  ASSIGN_OR_RETURN(actor_bin_, FindBinary("rpl-actor", "actor", options_.bin_dir));
  if (with_prometheus_ && access(prometheus_bin_.c_str(), X_OK) != 0) {
    return absl::NotFoundError(
        "prometheus: /usr/bin/prometheus not found (apt-get install prometheus)");
  }
  std::error_code ec;
  for (const char* sub : {"config", "logs", "replay", "learner", "prometheus"}) {
    fs::create_directories(out_ / sub, ec);
    if (ec) {
      return absl::InvalidArgumentError(
          absl::StrCat((out_ / sub).string(), ": cannot create: ", ec.message()));
    }
  }
  // DDS on loopback (no multicast, peers on 127.0.0.1, room for 50 participants), unless the
  // caller points CYCLONEDDS_URI somewhere.
  if (std::getenv("CYCLONEDDS_URI") == nullptr) {
    const fs::path dds = out_ / "config" / "cyclonedds.xml";
    std::ofstream(dds) << kLoopbackDdsConfig;
    setenv("CYCLONEDDS_URI", absl::StrCat("file://", fs::absolute(dds).string()).c_str(), 1);
  }
  return absl::OkStatus();
}

// Transport security: a dev-mode fleet CA and certificates (OUT/certs, afresh), or --insecure.
absl::Status FleetLauncher::WriteCertificates() {
  if (options_.insecure) {
    std::printf("rpl fleet: plaintext gRPC (--insecure)\n");
    return absl::OkStatus();
  }
  DevCertsOptions co;
  co.out_dir = certs_dir_.string();
  co.fleet = options_.fleet;
  for (int i = 0; i < options_.actors; ++i) co.actor_ids.push_back(absl::StrCat("a", i));
  co.overwrite = true;
  if (auto s = WriteDevCerts(co); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("certificates: ", s.message()));
  }
  std::printf("rpl fleet: mutual TLS, fleet %s, certificates in %s\n", options_.fleet.c_str(),
              certs_dir_.string().c_str());
  return absl::OkStatus();
}

YAML::Node FleetLauncher::TlsNode(const std::string& name) const {
  YAML::Node n(YAML::NodeType::Map);
  if (options_.insecure) {
    n["insecure"] = true;
  } else {
    n["ca"] = (certs_dir_ / "ca.crt").string();
    n["cert"] = (certs_dir_ / (name + ".crt")).string();
    n["key"] = (certs_dir_ / (name + ".key")).string();
  }
  return n;
}

absl::Status FleetLauncher::StartService(const std::string& name, const std::string& binary,
                                         const YAML::Node& config, absl::Duration listen_timeout,
                                         std::unique_ptr<LoggedProcess>* process,
                                         std::string* address, std::string* metrics) {
  const fs::path path = out_ / "config" / (name + ".yaml");
  RETURN_IF_ERROR(WriteYaml(config, path, header_));
  *process = std::make_unique<LoggedProcess>(name, out_ / "logs");  // StopAll stops it
  RETURN_IF_ERROR((*process)->Spawn({binary, "--config", path.string()}));
  ASSIGN_OR_RETURN(*address, (*process)->WaitForLine("listening on ", listen_timeout));
  ASSIGN_OR_RETURN(*metrics, (*process)->WaitForLine("metrics on ", absl::Seconds(10)));
  return absl::OkStatus();
}

absl::Status FleetLauncher::StartReplay() {
  YAML::Node rc = config_.replay;
  rc["tls"] = TlsNode("server");
  rc["listen_address"] = "127.0.0.1:0";
  rc["metrics_address"] = "127.0.0.1:0";
  rc["agent"] = config_.agent;
  rc["observation"] = config_.observation;
  rc["dds"]["domain_id"] = config_.domain_id;
  if (!rc["checkpoint"] || !rc["checkpoint"]["path"]) {
    rc["checkpoint"]["path"] = (out_ / "replay" / "table.ckpt").string();
  }
  // Durable by default, as the deployments run it (docs/reliability.md): the write-ahead log
  // and snapshots under OUT/replay/data unless the fleet config's replay section names a dir.
  if (!rc["durability"] || !rc["durability"]["dir"]) {
    rc["durability"]["dir"] = (out_ / "replay" / "data").string();
  }
  RETURN_IF_ERROR(StartService("replay", replay_bin_, rc, absl::Seconds(60), &replay_,
                               &replay_address_, &endpoints_.replay_metrics));
  std::printf("rpl fleet: replay on %s (metrics %s)\n", replay_address_.c_str(),
              endpoints_.replay_metrics.c_str());
  return absl::OkStatus();
}

// The policy signing key: OUT/keys/ (made on the first run, reused after), unless the config
// names its own or signing is off.
absl::Status FleetLauncher::PrepareSigningKey() {
  if (!options_.sign || config_.learner["signing_key_path"]) return absl::OkStatus();
  const fs::path keys = out_ / "keys";
  const fs::path priv = keys / kPrivateKeyFileName;
  std::error_code ec;
  if (!fs::exists(priv, ec)) {
    ASSIGN_OR_RETURN(auto made, WriteNewKeyPair(keys.string()));
    std::printf("rpl fleet: new policy signing key %s in %s\n", made.key_id().c_str(),
                keys.c_str());
  }
  ASSIGN_OR_RETURN(SigningKey key, SigningKey::Load(priv.string()));
  public_key_path_ = (keys / kPublicKeyFileName).string();
  auto pub = VerifyingKey::Load(public_key_path_);
  if (!pub.ok() || pub->key_id() != key.key_id()) {
    // A missing or stale public half: write it again from the private key.
    RETURN_IF_ERROR(key.public_key().Save(public_key_path_));
  }
  config_.learner["signing_key_path"] = priv.string();
  std::printf("rpl fleet: versions signed with key %s\n", key.key_id().c_str());
  return absl::OkStatus();
}

absl::Status FleetLauncher::StartLearner() {
  YAML::Node lc = config_.learner;
  lc["replay_address"] = replay_address_;
  lc["listen_address"] = "127.0.0.1:0";
  lc["metrics_address"] = "127.0.0.1:0";
  lc["out_dir"] = (out_ / "learner").string();
  lc["agent"] = config_.agent;
  if (!lc["sim"] || lc["sim"].IsNull()) lc["sim"] = YAML::Node(YAML::NodeType::Map);
  lc["sim"]["observation"] = config_.observation;
  lc["tls"] = TlsNode("server");
  if (!options_.insecure) {
    lc["tls"]["client_cert"] = (certs_dir_ / "learner.crt").string();
    lc["tls"]["client_key"] = (certs_dir_ / "learner.key").string();
    lc["fleet"] = options_.fleet;
  }
  RETURN_IF_ERROR(StartService("learner", learner_bin_, lc, absl::Seconds(120), &learner_,
                               &policy_address_, &endpoints_.learner_metrics));
  std::printf("rpl fleet: learner policy API on %s (metrics %s)\n", policy_address_.c_str(),
              endpoints_.learner_metrics.c_str());
  return absl::OkStatus();
}

absl::Status FleetLauncher::StartActors() {
  for (int i = 0; i < options_.actors; ++i) {
    const std::string id = absl::StrCat("a", i);
    YAML::Node ac = YAML::Clone(config_.actor);
    ac["actor_id"] = id;
    ac["vehicles"] = options_.vehicles_per_actor;
    ac["policy_address"] = policy_address_;
    ac["metrics_address"] = "127.0.0.1:0";
    ac["agent"] = config_.agent;
    if (!ac["sim"] || ac["sim"].IsNull()) ac["sim"] = YAML::Node(YAML::NodeType::Map);
    ac["sim"]["observation"] = config_.observation;
    ac["tls"] = TlsNode("actor-" + id);
    ac["dds"]["domain_id"] = config_.domain_id;
    // Each actor keeps the last policy version it applied (actor.h state_dir) in its own
    // directory: OUT/actors/<id>, or <actor.state_dir>/<id> when the fleet config names one.
    const YAML::Node base = config_.actor["state_dir"];
    ac["state_dir"] =
        (fs::absolute(base && base.IsScalar() ? fs::path(base.Scalar()) : out_ / "actors") / id)
            .string();
    if (!public_key_path_.empty() && !ac["policy_public_keys"]) {
      ac["policy_public_keys"].push_back(public_key_path_);
    }
    const fs::path path = out_ / "config" / ("actor-" + id + ".yaml");
    RETURN_IF_ERROR(WriteYaml(ac, path, header_));
    actors_.push_back(std::make_unique<LoggedProcess>("actor-" + id, out_ / "logs"));
    RETURN_IF_ERROR(actors_.back()->Spawn({actor_bin_, "--config", path.string()}));
  }
  for (auto& a : actors_) {
    ASSIGN_OR_RETURN(std::string m, a->WaitForLine("metrics on ", absl::Seconds(60)));
    endpoints_.actor_metrics.push_back(m);
  }
  std::printf("rpl fleet: %d actors x %d vehicles (metrics %s)\n", options_.actors,
              options_.vehicles_per_actor, absl::StrJoin(endpoints_.actor_metrics, ", ").c_str());
  return absl::OkStatus();
}

absl::Status FleetLauncher::StartPrometheus() {
  if (!with_prometheus_) return absl::OkStatus();
  std::ostringstream cfg;
  cfg << "global:\n  scrape_interval: 5s\nscrape_configs:\n"
      << "  - job_name: rpl-replay\n    static_configs:\n      - targets: ['"
      << endpoints_.replay_metrics << "']\n"
      << "  - job_name: rpl-learner\n    static_configs:\n      - targets: ['"
      << endpoints_.learner_metrics << "']\n"
      << "  - job_name: rpl-actor\n    static_configs:\n";
  for (size_t i = 0; i < endpoints_.actor_metrics.size(); ++i) {
    cfg << "      - targets: ['" << endpoints_.actor_metrics[i] << "']\n        labels: {actor: a"
        << i << "}\n";
  }
  std::ofstream(out_ / "config" / "prometheus.yml") << cfg.str();
  prometheus_ = std::make_unique<LoggedProcess>("prometheus", out_ / "logs");
  RETURN_IF_ERROR(prometheus_->Spawn(
      {prometheus_bin_, "--config.file=" + (out_ / "config" / "prometheus.yml").string(),
       "--storage.tsdb.path=" + (out_ / "prometheus").string(),
       "--web.listen-address=" + config_.prometheus_address}));
  const absl::Time deadline = absl::Now() + absl::Seconds(30);
  while (!HttpGet(config_.prometheus_address, "/-/ready", absl::Seconds(1)).ok()) {
    if (!prometheus_->Alive() || absl::Now() > deadline) {
      return absl::UnavailableError(absl::StrCat(
          "prometheus did not start on ", config_.prometheus_address, "; see ",
          prometheus_->err_path(), ": ", LoggedProcess::LastLines(prometheus_->err_path(), 3)));
    }
    absl::SleepFor(absl::Milliseconds(200));
  }
  std::printf("rpl fleet: prometheus on http://%s\n", config_.prometheus_address.c_str());
  return absl::OkStatus();
}

// The web dashboard: the page, and /api/fleet from a fresh scrape of every process plus the
// learning curve the main loop keeps.
absl::Status FleetLauncher::StartDashboard() {
  if (options_.dashboard_address == "off") return absl::OkStatus();
  ASSIGN_OR_RETURN(
      dashboard_,
      DashboardServer::Start(options_.dashboard_address, [this](const std::string& path) {
        if (path == "/" || path == "/index.html") {
          return HttpResponse{200, "text/html; charset=utf-8", DashboardPage()};
        }
        if (path == "/api/fleet") {
          const FleetSamples now = ScrapeAll(endpoints_);
          std::vector<CurvePoint> h;
          {
            std::lock_guard<std::mutex> lock(history_mu_);
            h = history_;
          }
          return HttpResponse{200, "application/json",
                              FleetApiJson(now.learner, now.replay, now.actors, h,
                                           absl::ToDoubleSeconds(absl::Now() - start_))};
        }
        return HttpResponse{404, "text/plain; charset=utf-8", "not found\n"};
      }));
  std::printf("rpl fleet: dashboard on http://%s/\n", dashboard_->address().c_str());
  return absl::OkStatus();
}

// One point of the learning curve: mean eval MPG over the vehicles, the learner's version.
void FleetLauncher::RecordCurve() {
  const FleetSamples now = ScrapeAll(endpoints_);
  const CurvePoint p{absl::ToDoubleSeconds(absl::Now() - start_), MeanEvalMpg(now.actors),
                     FindMetric(now.learner, "rpl_learner_policy_version").value_or(std::nan(""))};
  std::lock_guard<std::mutex> lock(history_mu_);
  history_.push_back(p);
  if (history_.size() > kMaxCurvePoints) {  // keep the whole span at half the resolution
    std::vector<CurvePoint> thinned;
    for (size_t i = 0; i < history_.size(); i += 2) thinned.push_back(history_[i]);
    if (thinned.back().elapsed_s != history_.back().elapsed_s) thinned.push_back(history_.back());
    history_.swap(thinned);
  }
}

void FleetLauncher::WriteFleetJson() const {
  std::ofstream f(out_ / "fleet.json", std::ios::trunc);
  f << "{\"replay\":{\"address\":\"" << replay_address_ << "\",\"metrics\":\""
    << endpoints_.replay_metrics << "\"},\"learner\":{\"address\":\"" << policy_address_
    << "\",\"metrics\":\"" << endpoints_.learner_metrics << "\"},";
  if (!options_.insecure) {
    f << "\"tls\":{\"fleet\":\"" << options_.fleet << "\",\"ca\":\""
      << (certs_dir_ / "ca.crt").string() << "\",\"cert\":\""
      << (certs_dir_ / "operator.crt").string() << "\",\"key\":\""
      << (certs_dir_ / "operator.key").string() << "\"},";
  }
  f << "\"actors\":[";
  for (size_t i = 0; i < endpoints_.actor_metrics.size(); ++i) {
    f << (i ? "," : "") << "{\"id\":\"a" << i << "\",\"metrics\":\"" << endpoints_.actor_metrics[i]
      << "\",\"vehicles\":" << options_.vehicles_per_actor << "}";
  }
  f << "],\"prometheus\":\"" << (with_prometheus_ ? config_.prometheus_address : "")
    << "\",\"dashboard\":\"" << (dashboard_ ? "http://" + dashboard_->address() + "/" : "")
    << "\"}\n";
}

absl::Status FleetLauncher::Supervise() {
  const absl::Time end = options_.duration_s > 0 ? start_ + absl::Seconds(options_.duration_s)
                                                 : absl::InfiniteFuture();
  absl::Time next_progress = start_ + absl::Seconds(options_.progress_period_s);
  absl::Time next_curve = start_;
  absl::Status result = absl::OkStatus();
  while (true) {
    const absl::Time now = absl::Now();
    if (now >= end) break;
    const absl::Time wake =
        std::min({end, next_progress, next_curve, now + absl::Milliseconds(500)});
    const timespec ts = absl::ToTimespec(std::max(absl::ZeroDuration(), wake - now));
    const int sig = sigtimedwait(&stop_signals_, nullptr, &ts);
    if (sig == SIGINT || sig == SIGTERM) {
      std::printf("rpl fleet: %s, stopping actors, learner, replay%s\n",
                  sig == SIGINT ? "SIGINT" : "SIGTERM", prometheus_ ? ", prometheus" : "");
      break;
    }
    // An actor that finished its drives (max_episodes) exits 0; once all have, the fleet
    // stops. Any other exit is an error.
    std::vector<LoggedProcess*> all = {replay_.get(), learner_.get()};
    for (auto& a : actors_) all.push_back(a.get());
    if (prometheus_) all.push_back(prometheus_.get());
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
    if (finished_actors == static_cast<int>(actors_.size())) {
      std::printf("rpl fleet: every actor finished its drives, stopping\n");
      break;
    }
    if (dashboard_ && absl::Now() >= next_curve) {
      RecordCurve();
      next_curve += kCurvePeriod;
    }
    if (absl::Now() >= next_progress) {
      std::printf("%s\n", ProgressLine(ScrapeAll(endpoints_), absl::Now() - start_).c_str());
      std::fflush(stdout);
      next_progress += absl::Seconds(options_.progress_period_s);
    }
  }
  // The last figures before the stop (unless just printed).
  if (absl::Now() - (next_progress - absl::Seconds(options_.progress_period_s)) >
      absl::Seconds(1)) {
    std::printf("%s\n", ProgressLine(ScrapeAll(endpoints_), absl::Now() - start_).c_str());
  }
  std::fflush(stdout);
  return result;
}

std::vector<std::string> FleetLauncher::StopAll() {
  if (dashboard_) {
    dashboard_->Stop();
    dashboard_.reset();
  }
  std::vector<std::string> unclean;
  auto stop = [&](LoggedProcess* p, int sig, absl::Duration timeout) {
    if (p != nullptr && p->Stop(sig, timeout) != 0) {
      unclean.push_back(absl::StrCat(p->name(), " (", p->DescribeExit(), ")"));
    }
  };
  for (auto& a : actors_) stop(a.get(), SIGINT, absl::Seconds(30));
  stop(learner_.get(), SIGINT, absl::Seconds(60));
  stop(replay_.get(), SIGINT, absl::Seconds(60));
  if (prometheus_) prometheus_->Stop(SIGTERM, absl::Seconds(10));
  actors_.clear();
  learner_.reset();
  replay_.reset();
  prometheus_.reset();
  return unclean;
}

absl::Status FleetLauncher::Run() {
  RETURN_IF_ERROR(Prepare());
  // Block the stop signals; Supervise waits for them (children get the default back).
  sigemptyset(&stop_signals_);
  sigaddset(&stop_signals_, SIGINT);
  sigaddset(&stop_signals_, SIGTERM);
  sigset_t old;
  pthread_sigmask(SIG_BLOCK, &stop_signals_, &old);
  signal(SIGINT, SIG_DFL);
  signal(SIGTERM, SIG_DFL);
  absl::Status started = WriteCertificates();
  for (absl::Status (FleetLauncher::*step)() :
       {&FleetLauncher::StartReplay, &FleetLauncher::PrepareSigningKey,
        &FleetLauncher::StartLearner, &FleetLauncher::StartActors, &FleetLauncher::StartPrometheus,
        &FleetLauncher::StartDashboard}) {
    if (!started.ok()) break;
    started = (this->*step)();
  }
  if (!started.ok()) {
    StopAll();
    pthread_sigmask(SIG_SETMASK, &old, nullptr);
    return started;
  }
  WriteFleetJson();
  std::printf("rpl fleet: running; Ctrl-C stops every process (addresses in %s)\n",
              (out_ / "fleet.json").string().c_str());
  std::fflush(stdout);
  const absl::Status result = Supervise();
  const std::vector<std::string> unclean = StopAll();
  pthread_sigmask(SIG_SETMASK, &old, nullptr);
  RETURN_IF_ERROR(result);
  if (!unclean.empty()) {
    return absl::InternalError(absl::StrCat("did not stop cleanly: ", absl::StrJoin(unclean, ", "),
                                            "; logs in ", (out_ / "logs").string()));
  }
  std::printf("rpl fleet: stopped; checkpoints in %s and %s\n", (out_ / "learner").string().c_str(),
              (out_ / "replay").string().c_str());
  return absl::OkStatus();
}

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
  fs::path out =
      fs::absolute(options.out_dir.empty() ? fs::path(config.out_dir) : fs::path(options.out_dir))
          .lexically_normal();
  FleetLauncher launcher(options, std::move(config), std::move(out));
  return launcher.Run();
}

}  // namespace rpl::cli
