// rpl: the rpl-powertrain command line. Parses flags, loads the config, calls the library and
// maps its Status to an exit code (0 ok, 1 runtime error, 2 bad input).
#include <pthread.h>
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/string_view.h"
#include "actor/policy_client.h"
#include "bench/fleet_bench.h"
#include "bench/learner_bench.h"
#include "bench/policy_api_bench.h"
#include "bench/replay_bench.h"
#include "bench/sim_bench.h"
#include "cli/fleet.h"
#include "cli/health.h"
#include "cli/report.h"
#include "common/allocator.h"
#include "common/atomic_file.h"
#include "common/dev_certs.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/eval.h"
#include "fleet_sim/world.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "learner/train.h"
#include "nlohmann/json.hpp"

namespace {

using namespace rpl;
using nlohmann::json;

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "rpl: %s\n", std::string(s.message()).c_str());
  return absl::IsInvalidArgument(s) || absl::IsNotFound(s) ? 2 : 1;
}

// rpl keygen: a new policy signing key pair in `dir`.
int RunKeygen(const std::string& dir, bool force, bool as_json) {
  auto key = WriteNewKeyPair(dir, force);
  if (!key.ok()) return Fail(key.status());
  const std::string priv = (std::filesystem::path(dir) / kPrivateKeyFileName).string();
  const std::string pub = (std::filesystem::path(dir) / kPublicKeyFileName).string();
  if (as_json) {
    std::cout << json{{"key_id", key->key_id()}, {"private_key", priv}, {"public_key", pub}}.dump()
              << std::endl;
  } else {
    std::cout << "key " << key->key_id()
              << "\n  private (learner's signing_key_path, mode 0600): " << priv
              << "\n  public (actors' policy_public_keys): " << pub << std::endl;
  }
  return 0;
}

json PolicyJson(const learner::PublishedPolicy& p) {
  return json{{"version", p.version},
              {"create_time_unix_ms", p.create_time_unix_ms},
              {"agent", policy::AgentKindName(p.kind)},
              {"layer_sizes", p.layer_sizes},
              {"sha256", p.weights_sha256},
              {"residual_active", p.residual_active},
              {"rollback", p.rollback},
              {"rollback_to_version", p.rollback_to_version},
              {"signing_key_id", p.signing_key_id}};
}

absl::StatusOr<std::unique_ptr<learner::PolicyStore>> OpenStore(const std::string& dir,
                                                                const std::string& key_path) {
  if (!std::filesystem::is_directory(dir)) {
    return absl::NotFoundError("--store " + dir + ": not a directory");
  }
  learner::PolicyStoreOptions options{.directory = dir};
  if (!key_path.empty()) {
    auto key = SigningKey::Load(key_path);
    if (!key.ok()) return key.status();
    options.signing_key = std::make_shared<const SigningKey>(*std::move(key));
  }
  return learner::PolicyStore::Open(options);
}

// rpl policy rollback: a signed rollback version in a (stopped) learner's store.
int RunPolicyRollback(const std::string& store_dir, uint64_t to, const std::string& key_path,
                      bool as_json) {
  auto store = OpenStore(store_dir, key_path);
  if (!store.ok()) return Fail(store.status());
  auto p = (*store)->PublishRollback(to);
  if (!p.ok()) return Fail(p.status());
  if (as_json) {
    std::cout << PolicyJson(**p).dump() << std::endl;
  } else {
    std::cout << "published version " << (*p)->version << ": rollback to the weights of version "
              << (*p)->rollback_to_version << " (sha256 " << (*p)->weights_sha256
              << ", signed by key " << (*p)->signing_key_id << ")" << std::endl;
  }
  return 0;
}

// rpl policy list: the versions a store holds (verified with --key).
int RunPolicyList(const std::string& store_dir, const std::string& key_path, bool as_json) {
  auto store = OpenStore(store_dir, key_path);
  if (!store.ok()) return Fail(store.status());
  json all = json::array();
  for (const auto& p : (*store)->List()) {
    if (as_json) {
      all.push_back(PolicyJson(*p));
    } else {
      std::cout << "version " << p->version << " created_ms " << p->create_time_unix_ms << " "
                << policy::AgentKindName(p->kind) << " residual "
                << (p->residual_active ? "on" : "off") << " sha256 " << p->weights_sha256
                << (p->rollback ? " rollback_to " + std::to_string(p->rollback_to_version) : "")
                << (p->signing_key_id.empty() ? " unsigned" : " key " + p->signing_key_id)
                << std::endl;
    }
  }
  if (as_json) std::cout << all.dump() << std::endl;
  return (*store)->load_errors().empty() ? 0 : 1;
}

bool AnyTlsFlag(const TlsConfig& tls) {
  return !tls.ca_file.empty() || !tls.cert_file.empty() || !tls.key_file.empty();
}

// --tls-ca, --tls-cert and --tls-key go together: InvalidArgument naming the first one missing
// when some are given, followed by `why`.
absl::Status CheckTlsFlagsTogether(const TlsConfig& tls, absl::string_view why) {
  if (!AnyTlsFlag(tls)) return absl::OkStatus();
  const std::pair<const char*, const std::string*> parts[] = {
      {"--tls-ca", &tls.ca_file}, {"--tls-cert", &tls.cert_file}, {"--tls-key", &tls.key_file}};
  for (const auto& [flag, value] : parts) {
    if (value->empty()) return absl::InvalidArgumentError(absl::StrCat(flag, " is missing: ", why));
  }
  return absl::OkStatus();
}

// The transport security and signing of a command that serves policies (`rpl serve-policy`,
// `rpl train --serve`): the settings rpl-learner takes from its config (tls, fleet,
// signing_key_path), as flags. Without any, plaintext and unsigned, as rpl-learner without a
// tls section and a signing_key_path.
struct ServeSecurityFlags {
  TlsConfig tls;
  std::string fleet;
  std::string signing_key;
};

void AddServeSecurityOptions(CLI::App* cmd, ServeSecurityFlags* f) {
  cmd->add_option("--tls-ca", f->tls.ca_file,
                  "Mutual TLS: the fleet CA certificate (PEM); clients must present a "
                  "certificate it signed (with --tls-cert, --tls-key, --fleet)");
  cmd->add_option("--tls-cert", f->tls.cert_file,
                  "Mutual TLS: the server certificate (PEM, e.g. server.crt of `rpl certs`)");
  cmd->add_option("--tls-key", f->tls.key_file, "Mutual TLS: its private key (PEM)");
  cmd->add_option("--fleet", f->fleet,
                  "With TLS: the fleet whose certificates may download (spiffe://rpl/<fleet>/...; "
                  "an actor certificate only for its own vehicles)");
  cmd->add_option("--signing-key", f->signing_key,
                  "Sign every published version with this Ed25519 private key "
                  "(policy_signing_key.pem of `rpl keygen`, mode 0600)");
}

// Checks the flags and loads what they name before anything is served or published: every TLS
// file (errors name the file), the signing key. InvalidArgument naming the flag otherwise.
// Returns the signing key, null without --signing-key.
absl::StatusOr<std::shared_ptr<const SigningKey>> LoadServeSecurity(const ServeSecurityFlags& f) {
  const TlsConfig& tls = f.tls;
  if (absl::Status s = CheckTlsFlagsTogether(
          tls, "mutual TLS needs --tls-ca, --tls-cert and --tls-key together");
      !s.ok()) {
    return s;
  }
  if (AnyTlsFlag(tls)) {
    if (f.fleet.empty()) {
      return absl::InvalidArgumentError(
          "--fleet is required with --tls-ca (the fleet whose vehicle certificates may "
          "download, as rpl-learner's fleet)");
    }
  } else if (!f.fleet.empty()) {
    return absl::InvalidArgumentError(
        "--fleet needs --tls-ca, --tls-cert and --tls-key (the fleet is read from the client "
        "certificates)");
  }
  if (!f.fleet.empty()) {
    if (!ParseIdentityUri(IdentityUri({f.fleet, "learner", "learner"})).ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--fleet '", f.fleet, "' has to be 1..64 bytes of letters, digits, _ . -"));
    }
  }
  if (absl::Status s = CheckTlsFiles(tls); !s.ok()) {
    // Missing, unreadable or garbage PEM files are bad input (exit 2), named in the message.
    return absl::InvalidArgumentError(absl::StrCat("TLS: ", s.message()));
  }
  if (f.signing_key.empty()) return std::shared_ptr<const SigningKey>();
  auto key = SigningKey::Load(f.signing_key);
  if (!key.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--signing-key: ", key.status().message()));
  }
  return std::make_shared<const SigningKey>(*std::move(key));
}

// "mutual TLS (fleet F, ca FILE, cert FILE)" or a plaintext warning (rpl-learner warns the
// same without a tls section); and the signing.
std::string ServeSecuritySummary(const ServeSecurityFlags& f, const SigningKey* key) {
  return absl::StrCat(
      f.tls.enabled()
          ? absl::StrCat("mutual TLS (fleet ", f.fleet, ", ca ", f.tls.ca_file, ", cert ",
                         f.tls.cert_file, ")")
          : "warning: gRPC plaintext (no --tls-ca/--tls-cert/--tls-key), as rpl-learner "
            "without a tls section",
      ", ",
      key != nullptr ? absl::StrCat("versions signed with key ", key->key_id())
                     : "versions unsigned (no --signing-key)");
}

absl::StatusOr<fleet_sim::SimConfig> LoadConfig(const std::string& path) {
  if (path.empty()) return fleet_sim::SimConfig();
  return fleet_sim::LoadSimConfig(path);
}

int RunEval(const std::string& config_path, const std::string& policy,
            fleet_sim::EvalOptions options, bool as_json) {
  auto config = LoadConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  absl::StatusOr<fleet_sim::EvalResult> r;
  if (fleet_sim::ParseBuiltinPolicy(policy, &options.policy)) {
    r = fleet_sim::RunEvaluation(*config, options);
  } else {
    // A policy file, or a training output directory holding policy.rplw.
    std::string path = policy;
    if (std::filesystem::is_directory(path)) path += "/policy.rplw";
    if (!std::filesystem::exists(path)) {
      return Fail(absl::InvalidArgumentError("--policy " + policy + ": not a built-in policy (" +
                                             fleet_sim::BuiltinPolicyNames() +
                                             "), a policy file or a training directory"));
    }
    auto agent = learner::LoadAgentPolicy(path);
    if (!agent.ok()) return Fail(agent.status());
    // The policy's input size says which state it reads. Without --config the trucks report
    // that state; a --config has to give it.
    if (config_path.empty()) {
      config->observation = policy::ObservationModeName(agent->observation());
    } else {
      auto mode = policy::ParseObservationMode(config->observation);
      if (!mode.ok()) return Fail(mode.status());
      if (absl::Status s = policy::CheckPolicyObservation(*agent, *mode); !s.ok()) {
        return Fail(absl::InvalidArgumentError(
            absl::StrCat(path, ": ", s.message(), " (--config ", config_path,
                         "): evaluate it with a sim config whose observation is ",
                         policy::ObservationModeName(agent->observation()))));
      }
    }
    r = learner::EvaluateAgent(*config, *agent, options);
  }
  if (!r.ok()) return Fail(r.status());
  if (as_json) {
    json j = {{"cycle", r->cycle},
              {"policy", r->policy},
              {"runs", r->runs},
              {"mpg_mean", r->mpg_mean},
              {"mpg_std", r->mpg_std},
              {"accel_rmse", r->accel_rmse},
              {"shifts_mean", r->shifts_mean},
              {"travel_time_s_mean", r->travel_time_s_mean},
              {"distance_km_mean", r->distance_km_mean},
              {"fuel_kg_mean", r->fuel_kg_mean},
              {"collisions", r->collisions},
              {"min_gap_m", r->min_gap_m},
              {"mean_reward", r->mean_reward},
              {"corridor_violation_s", r->corridor_violation_s},
              {"max_headway_s", r->max_headway_s},
              {"interruption_s_mean", r->interruption_s},
              {"arbitrations_mean", r->arbitrations},
              {"gear_off_source_share", r->gear_off_source_share},
              {"noise", options.noise},
              {"seed", options.seed}};
    json terms = json::object();
    for (int q = 0; q < fleet_sim::kNumAllTerms; ++q) {
      terms[fleet_sim::AnyRewardTermName(q)] = r->term_means[q];
    }
    j["reward_term_means"] = terms;
    if (options.dp_grid_error) {
      j["dp_grid"] = {
          {"mpg_run0", r->dp_mpg_run0},
          {"mpg_run0_half_steps", r->dp_mpg_run0_fine},
          {"rel_diff", r->dp_mpg_run0_fine > 0
                           ? (r->dp_mpg_run0_fine - r->dp_mpg_run0) / r->dp_mpg_run0_fine
                           : 0.0}};
    }
    std::cout << j.dump() << "\n";
  } else {
    std::printf("cycle %s, policy %s, %d run(s)%s\n", r->cycle.c_str(), r->policy.c_str(), r->runs,
                options.noise ? " with lead-vehicle noise" : "");
    std::printf("  MPG            %.3f +- %.3f\n", r->mpg_mean, r->mpg_std);
    std::printf("  accel RMSE     %.3f m/s^2\n", r->accel_rmse);
    std::printf("  shifts         %.1f\n", r->shifts_mean);
    std::printf("  travel time    %.1f s\n", r->travel_time_s_mean);
    std::printf("  distance       %.3f km (lead's trace %.3f km)\n", r->distance_km_mean,
                r->cycle_distance_km);
    std::printf("  fuel           %.3f kg\n", r->fuel_kg_mean);
    std::printf("  collisions     %d (smallest gap %.2f m)\n", r->collisions, r->min_gap_m);
    std::printf("  corridor       %.1f s outside per run (largest headway %.1f s)\n",
                r->corridor_violation_s, r->max_headway_s);
    std::printf("  interruption   %.1f s per run, %.1f arbitrations per run\n", r->interruption_s,
                r->arbitrations);
    std::printf("  mean reward    %.5f\n", r->mean_reward);
  }
  return 0;
}

// Stop signals during `rpl train`: blocked in every thread (gRPC's inherit the mask) and taken
// by one thread. The first sets `stop` (the loop finishes the cycle and its checkpoint); a
// second ends the process at once.
class TrainSignals {
 public:
  TrainSignals() {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set_, nullptr);
    thread_ = std::thread([this] {
      const timespec period{0, 200 * 1000 * 1000};
      while (!done_.load()) {
        int sig = sigtimedwait(&set_, nullptr, &period);
        if (sig <= 0) continue;
        if (stop_.exchange(true)) std::_Exit(128 + sig);
        signal_ = sig;
        std::fprintf(stderr,
                     "rpl train: %s, stopping after this cycle's checkpoint (again: at once)\n",
                     sig == SIGINT ? "SIGINT" : "SIGTERM");
      }
    });
  }
  ~TrainSignals() {
    done_.store(true);
    thread_.join();
  }
  const std::atomic<bool>* stop() const { return &stop_; }
  bool stopped() const { return stop_.load(); }

 private:
  sigset_t set_;
  std::atomic<bool> stop_{false}, done_{false};
  std::atomic<int> signal_{0};
  std::thread thread_;
};

int RunTrain(const std::string& agent_name, const std::string& config_path,
             const std::string& out_dir, bool resume, int cycles, uint64_t seed, int publish_every,
             const std::string& serve, const ServeSecurityFlags& security, bool as_json) {
  learner::TrainConfig config;
  if (!config_path.empty()) {
    auto loaded = learner::LoadTrainConfig(config_path);
    if (!loaded.ok()) return Fail(loaded.status());
    config = *loaded;
  }
  if (!agent_name.empty()) {
    auto kind = policy::ParseAgentKind(agent_name);
    if (!kind.ok()) return Fail(kind.status());
    config.agent = *kind;
  }
  if (cycles > 0) config.cycles = cycles;
  if (seed > 0) {
    config.seed = seed;
    config.mpo.seed = seed;
  }
  if (publish_every >= 0) config.publish_every_updates = publish_every;
  if (!serve.empty() && config.publish_every_updates <= 0) {
    return Fail(absl::InvalidArgumentError(
        "--serve needs publishing: set publish_every_updates in the config or --publish-every"));
  }
  if (absl::Status v = config.Validate(); !v.ok()) return Fail(v);
  if (serve.empty() && (AnyTlsFlag(security.tls) || !security.fleet.empty())) {
    return Fail(absl::InvalidArgumentError(
        "--tls-ca, --tls-cert, --tls-key and --fleet secure the policy service: give --serve"));
  }
  if (!security.signing_key.empty() && config.publish_every_updates <= 0) {
    return Fail(absl::InvalidArgumentError(
        "--signing-key signs published versions: set publish_every_updates in the config or "
        "--publish-every"));
  }
  auto signing_key = LoadServeSecurity(security);
  if (!signing_key.ok()) return Fail(signing_key.status());
  std::fprintf(stderr, "rpl train: agent %s, %d cycles on %s, output %s\n",
               policy::AgentKindName(config.agent), config.cycles, config.train_cycle.c_str(),
               out_dir.c_str());
  TrainSignals signals;
  learner::TrainHooks hooks{.stop = signals.stop()};
  std::unique_ptr<learner::PolicyStore> store;
  std::unique_ptr<learner::PolicyServer> server;
  if (config.publish_every_updates > 0) {
    auto opened = learner::PolicyStore::Open(
        {.directory = learner::PolicyVersionsDir(out_dir), .signing_key = *signing_key});
    if (!opened.ok()) return Fail(opened.status());
    store = std::move(*opened);
    hooks.store = store.get();
  }
  if (!serve.empty()) {
    auto started = learner::PolicyServer::Start(
        store.get(), {.listen_address = serve, .tls = security.tls, .fleet = security.fleet});
    if (!started.ok()) return Fail(started.status());
    server = std::move(*started);
    if (as_json) {
      std::cout << json{{"policy_service", server->address()}}.dump() << std::endl;
    } else {
      std::cout << "policy service listening on " << server->address() << std::endl;
    }
    std::fprintf(stderr, "rpl train: serving versions from %s (latest now %llu), %s\n",
                 learner::PolicyVersionsDir(out_dir).c_str(),
                 static_cast<unsigned long long>(store->latest_version()),
                 ServeSecuritySummary(security, signing_key->get()).c_str());
  }
  auto stop_serving = [&] {
    if (server) server->Shutdown();
    if (store) store->Close();
  };
  absl::Status s = learner::RunTraining(
      config, out_dir, resume,
      [&](const learner::CurveRow& r) {
        if (as_json) {
          json j = {{"cycle", r.cycle},
                    {"updates", r.updates},
                    {"eval_mpg", r.eval_mpg},
                    {"eval_accel_rmse", r.eval_accel_rmse},
                    {"eval_shifts", r.eval_shifts},
                    {"residual_active", r.residual_active},
                    {"train_mpg", r.train_mpg},
                    {"critic_loss", r.critic_loss},
                    {"wall_s", r.wall_s}};
          std::cout << j.dump() << std::endl;
        } else {
          std::printf(
              "cycle %4d  updates %7lld  eval MPG %.3f  RMSE %.3f  shifts %4.0f  %s  "
              "critic loss %.4g  %.0f s\n",
              r.cycle, static_cast<long long>(r.updates), r.eval_mpg, r.eval_accel_rmse,
              r.eval_shifts, r.residual_active ? "residual on " : "residual off", r.critic_loss,
              r.wall_s);
          std::fflush(stdout);
        }
      },
      hooks);
  stop_serving();
  if (s.code() == absl::StatusCode::kCancelled && signals.stopped()) {
    // A clean stop on request, as serve-policy's: exit 0.
    std::fprintf(stderr, "rpl train: %s\n", std::string(s.message()).c_str());
    return 0;
  }
  if (!s.ok()) return Fail(s);
  if (store) {
    std::fprintf(stderr, "rpl train: published versions up to %llu in %s\n",
                 static_cast<unsigned long long>(store->latest_version()),
                 learner::PolicyVersionsDir(out_dir).c_str());
  }
  return 0;
}

int RunBenchSim(const std::string& config_path, double min_time_s, bool as_json) {
  auto config = LoadConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  auto figures = bench::RunSimBench(*config, {1, 1024}, min_time_s);
  if (!figures.ok()) return Fail(figures.status());
  json results = json::array();
  for (const auto& f : *figures) {
    results.push_back({{"name", f.name},
                       {"vehicles", f.vehicles},
                       {"steps_per_s", f.steps_per_s},
                       {"ns_per_step", f.ns_per_step},
                       {"iterations", f.iterations}});
  }
  json j = {{"benchmark", "sim"},
            {"threads", 1},
            {"policy", "baseline"},
            {"cycle", "ftp75+hudds"},
            {"results", results}};
  if (as_json) {
    std::cout << j.dump() << "\n";
  } else {
    for (const auto& f : *figures) {
      std::printf("%-28s %5d vehicles  %12.0f steps_per_s  %8.1f ns/step\n", f.name.c_str(),
                  f.vehicles, f.steps_per_s, f.ns_per_step);
    }
  }
  return 0;
}

// `rpl bench learner`. Exit 0 with the Eigen figures when the PyTorch reference could not run
// (a warning on stderr says why), unless require_pytorch: then 1.
int RunBenchLearner(const bench::LearnerBenchOptions& options, bool require_pytorch, bool as_json) {
  auto r = bench::RunLearnerBench(options);
  if (!r.ok()) return Fail(r.status());
  if (!r->pytorch_ran && r->pytorch_status != "skipped") {
    std::fprintf(
        stderr, "rpl bench learner: PyTorch reference not run (%s): %s; %s\n",
        r->pytorch_status.c_str(), r->pytorch_not_run_reason.c_str(),
        require_pytorch ? "failing (--require-pytorch)" : "reporting the Eigen figures only");
  }
  if (r->pytorch_ran && !r->pytorch_blas_optimised) {
    std::fprintf(stderr,
                 "rpl bench learner: warning: torch runs its matrix products in %s BLAS (%s), "
                 "far slower than an optimised one: the PyTorch figures are not representative "
                 "and meets_goal stays false (apt-get install libopenblas0-pthread)\n",
                 r->pytorch_blas.empty() ? "an unknown" : r->pytorch_blas.c_str(),
                 r->pytorch_blas_library.empty() ? "?" : r->pytorch_blas_library.c_str());
  }
  if (as_json) {
    std::cout << bench::LearnerBenchResultToJson(*r) << std::endl;
  } else {
    std::printf(
        "MPO learner update: %d transitions as %d sequences x %d steps, M = %d, "
        "hidden %s, %d thread(s)\n",
        r->batch_transitions, r->num_sequences, r->sequence_length, r->num_samples,
        json(r->hidden_sizes).dump().c_str(), r->threads);
    std::printf("  %-34s %12s %12s\n", "", "ours (Eigen)", "PyTorch");
    auto pt = [&](double v, const char* fmt) {
      if (!r->pytorch_ran) return std::string("-");
      char buf[64];
      std::snprintf(buf, sizeof(buf), fmt, v);
      return std::string(buf);
    };
    std::printf("  %-34s %12.3f %12s\n", "updates_per_s", r->updates_per_s,
                pt(r->pytorch_updates_per_s, "%.3f").c_str());
    std::printf("  %-34s %12.1f %12s\n", "ms_per_update", r->ms_per_update,
                pt(r->pytorch_ms_per_update, "%.1f").c_str());
    std::printf(
        "  %-34s %12.1f %12s\n",
        ("estep_critic_forward_ms (" + std::to_string(r->estep_critic_samples) + ")").c_str(),
        r->estep_critic_forward_ms, pt(r->pytorch_estep_critic_forward_ms, "%.1f").c_str());
    if (r->dense_kernel) {
      std::printf("  %-34s %12.1f   (the same on Eigen's products, no dense kernel)\n",
                  "eigen_estep_critic_forward_ms", r->eigen_estep_critic_forward_ms);
    }
    if (r->pytorch_ran) {
      std::printf(
          "  speedup_vs_pytorch %.2fx (goal %.0fx: %s); E-step critic forward %.2fx; "
          "torch %s, %s BLAS\n",
          r->speedup_vs_pytorch, bench::kLearnerGoalSpeedupVsPytorch,
          r->meets_goal               ? "met"
          : r->pytorch_blas_optimised ? "not met"
                                      : "not judged, reference BLAS",
          r->estep_critic_forward_speedup_vs_pytorch, r->torch_version.c_str(),
          r->pytorch_blas.c_str());
    }
  }
  return require_pytorch && !r->pytorch_ran ? 1 : 0;
}

// Prints a service benchmark's figures: the JSON object, or one "name value" line per figure.
int PrintFigures(const absl::StatusOr<json>& r, bool as_json) {
  if (!r.ok()) return Fail(r.status());
  if (as_json) {
    std::cout << r->dump() << std::endl;
  } else {
    for (const auto& [k, v] : r->items()) std::printf("  %-32s %s\n", k.c_str(), v.dump().c_str());
  }
  return 0;
}

int RunInspect(const std::string& what, const std::string& config_path, bool as_json) {
  auto config = LoadConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  const double cap = config->vehicle.max_road_speed_kmh / 3.6;
  if (what == "cycles") {
    json list = json::array();
    for (const std::string& name : fleet_sim::KnownCycleNames()) {
      auto c = fleet_sim::ResolveCycle(name, cap);
      if (!c.ok()) return Fail(c.status());
      list.push_back({{"name", name},
                      {"duration_s", c->duration_s()},
                      {"distance_km", c->DistanceM() / 1000.0},
                      {"max_speed_kmh", c->max_speed_mps() * 3.6}});
    }
    if (as_json) {
      std::cout << list.dump() << "\n";
    } else {
      for (const auto& c : list) {
        std::printf("%-16s %7.0f s %9.3f km  max %6.1f km/h\n",
                    c["name"].get<std::string>().c_str(), c["duration_s"].get<double>(),
                    c["distance_km"].get<double>(), c["max_speed_kmh"].get<double>());
      }
    }
    return 0;
  }
  auto world = fleet_sim::World::Create(*config, {fleet_sim::DriveCycle("none", 1.0, {0, 0})});
  if (!world.ok()) return Fail(world.status());
  const auto& e = (*world)->engine();
  const auto& r = e.repair_report();
  json j = {{"format", config->engine.format}, {"speeds", r.speeds}};
  if (e.from_vecto()) {
    // Used as it is: VECTO maps are certified and cover the motoring region.
    const auto& v = e.vecto_report();
    j["repair"] = "none (VECTO map, used as it is)";
    j["vecto"] = {{"map_points", v.map_points},
                  {"triangles", v.triangles},
                  {"hull_points", v.hull_points},
                  {"covers_convex_hull", v.covers_convex_hull},
                  {"full_load_points", v.full_load_points},
                  {"grid_rpm_step", v.grid_rpm_step},
                  {"grid_torque_step_nm", v.grid_torque_step_nm},
                  {"grid_nodes", v.grid_nodes},
                  {"grid_nodes_outside_envelope", v.grid_nodes_outside_envelope},
                  {"envelope_nodes_extrapolated", v.envelope_nodes_extrapolated},
                  {"error_points", v.error_points},
                  {"max_error_at_map_points_g_per_s", v.max_error_at_map_points_g_per_s},
                  {"max_rel_error_at_map_points", v.max_rel_error_at_map_points},
                  {"random_points", v.random_points},
                  {"max_error_random_g_per_s", v.max_error_random_g_per_s},
                  {"rms_error_random_g_per_s", v.rms_error_random_g_per_s},
                  {"pt1_min_s", v.pt1_min_s},
                  {"pt1_max_s", v.pt1_max_s}};
  } else {
    j["dip_cells_changed"] = r.dip_cells_changed;
    j["max_dip_change_g_per_s"] = r.max_dip_change_g_per_s;
    j["low_region_cells_replaced"] = r.low_region_cells_replaced;
  }
  j.update(json{{"idle_rpm", e.idle_rpm()},
                {"governed_rpm", e.governed_rpm()},
                {"idle_fuel_g_per_s", r.idle_fuel_g_per_s},
                {"source_idle_fuel_g_per_s", r.source_idle_fuel_g_per_s},
                {"motoring_torque_at_idle_nm", r.motoring_torque_at_idle_nm},
                {"motoring_torque_at_governed_nm", r.motoring_torque_at_governed_nm},
                {"min_bsfc_g_per_kwh", r.min_bsfc_g_per_kwh},
                {"min_bsfc_rpm", r.min_bsfc_rpm},
                {"min_bsfc_torque_nm", r.min_bsfc_torque_nm},
                {"willans_efficiency_min", r.willans_efficiency_min},
                {"willans_efficiency_max", r.willans_efficiency_max},
                {"max_fuel_g_per_s", e.MaxFuelRateGPerS()},
                {"peak_torque_nm", e.PeakTorqueNm()},
                {"max_wheel_torque_nm", (*world)->max_wheel_torque_nm()}});
  std::cout << (as_json ? j.dump() : j.dump(2)) << "\n";
  return 0;
}

// Publishes a policy file and serves it until SIGINT or SIGTERM.
int RunServePolicy(const std::string& policy_path, const std::string& listen,
                   const std::string& store_dir, const ServeSecurityFlags& security, bool as_json) {
  // Block the stop signals in every thread (gRPC's inherit this mask) and wait for them here.
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);

  // A policy file, or a training output directory holding policy.rplw (as for rpl eval).
  const std::string path =
      std::filesystem::is_directory(policy_path) ? policy_path + "/policy.rplw" : policy_path;
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail(absl::NotFoundError("--policy " + path + ": cannot open"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  // The TLS files and the signing key are checked before anything is published (a store
  // directory gets no version from a command that then fails).
  auto signing_key = LoadServeSecurity(security);
  if (!signing_key.ok()) return Fail(signing_key.status());
  auto store = learner::PolicyStore::Open({.directory = store_dir, .signing_key = *signing_key});
  if (!store.ok()) return Fail(store.status());
  auto published = (*store)->PublishBytes(bytes.str(), path);
  if (!published.ok()) return Fail(published.status());
  auto server = learner::PolicyServer::Start(
      store->get(), {.listen_address = listen, .tls = security.tls, .fleet = security.fleet});
  if (!server.ok()) return Fail(server.status());
  const auto& p = **published;
  if (as_json) {
    json j = {{"address", (*server)->address()},
              {"version", p.version},
              {"agent", policy::AgentKindName(p.kind)},
              {"layer_sizes", p.layer_sizes},
              {"sha256", p.weights_sha256},
              {"tls", security.tls.enabled()},
              {"fleet", security.fleet},
              {"signing_key_id", p.signing_key_id}};
    std::cout << j.dump() << std::endl;
  } else {
    std::cout << "rpl serve-policy: listening on " << (*server)->address() << std::endl;
    std::fprintf(stderr, "rpl serve-policy: version %llu (%s, actor %s, sha256 %s) from %s\n",
                 static_cast<unsigned long long>(p.version), policy::AgentKindName(p.kind),
                 absl::StrJoin(p.layer_sizes, "x").c_str(), p.weights_sha256.c_str(), path.c_str());
  }
  std::fprintf(stderr, "rpl serve-policy: %s\n",
               ServeSecuritySummary(security, signing_key->get()).c_str());
  int sig = 0;
  sigwait(&stop, &sig);
  std::fprintf(stderr, "rpl serve-policy: %s, shutting down\n",
               sig == SIGINT ? "SIGINT" : "SIGTERM");
  (*server)->Shutdown();
  (*store)->Close();
  return 0;
}

// Downloads the latest (or a given) version and writes it as a policy file.
int RunFetchPolicy(const std::string& server, const std::string& vehicle, const std::string& out,
                   uint64_t version, double timeout_s, const TlsConfig& tls,
                   const std::vector<std::string>& public_keys, bool as_json) {
  const bool any_tls = AnyTlsFlag(tls);
  if (absl::Status s = CheckTlsFlagsTogether(
          tls,
          "over TLS the policy API requires a client certificate of the fleet CA "
          "(--tls-ca, --tls-cert and --tls-key together)");
      !s.ok()) {
    return Fail(s);
  }
  std::shared_ptr<actor::PolicyTrust> trust;
  if (!public_keys.empty()) {
    auto keys = TrustedKeys::Load(public_keys);
    if (!keys.ok()) {
      return Fail(
          absl::InvalidArgumentError(absl::StrCat("--public-key: ", keys.status().message())));
    }
    trust = std::make_shared<actor::PolicyTrust>();
    trust->keys = *std::move(keys);
    trust->require_signed = true;
  }
  auto client = actor::PolicyClient::Create({.server_address = server,
                                             .vehicle_id = vehicle,
                                             .rpc_timeout = absl::Seconds(timeout_s),
                                             .trust = trust,
                                             .tls = tls});
  if (!client.ok()) {
    if (absl::IsNotFound(client.status()) || absl::IsPermissionDenied(client.status())) {
      return Fail(absl::InvalidArgumentError(absl::StrCat("TLS: ", client.status().message())));
    }
    return Fail(client.status());
  }
  auto got = version > 0 ? (*client)->Fetch(version) : (*client)->FetchLatest();
  if (!got.ok()) {
    if (absl::IsUnavailable(got.status()) && !any_tls) {
      // A TLS server refuses a plaintext client in the handshake: say what to try.
      return Fail(absl::Status(
          got.status().code(),
          absl::StrCat(got.status().message(),
                       " (if the server runs mutual TLS, give --tls-ca, --tls-cert and --tls-key "
                       "with a client certificate of its fleet)")));
    }
    return Fail(got.status());
  }
  if (absl::Status s = WriteFileAtomically(out, got->weights); !s.ok()) return Fail(s);
  if (as_json) {
    json j = {{"version", got->version},
              {"agent", policy::AgentKindName(got->policy.kind)},
              {"layer_sizes", got->policy.actor.layer_sizes()},
              {"residual_active", got->policy.residual_active},
              {"sha256", got->weights_sha256},
              {"bytes", got->weights.size()},
              {"signing_key_id", got->signing_key_id},
              {"signature_verified", got->signature_verified},
              {"out", out}};
    std::cout << j.dump() << "\n";
  } else {
    std::printf("fetched version %llu (%s, actor %s, sha256 %s) from %s -> %s\n",
                static_cast<unsigned long long>(got->version),
                policy::AgentKindName(got->policy.kind),
                absl::StrJoin(got->policy.actor.layer_sizes(), "x").c_str(),
                got->weights_sha256.c_str(), server.c_str(), out.c_str());
    if (got->signature_verified) {
      std::printf("  signature verified (key %s)\n", got->signing_key_id.c_str());
    } else if (!got->signing_key_id.empty()) {
      std::printf("  signed by key %s, not verified (no --public-key)\n",
                  got->signing_key_id.c_str());
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  rpl::TuneAllocatorForLargeBatches();
  CLI::App app{"rpl-powertrain: residual policy learning for truck powertrain control"};
  app.require_subcommand(1);
  bool as_json = false;

  // rpl eval
  CLI::App* eval = app.add_subcommand("eval", "Evaluate a policy: one Table 2 row");
  std::string eval_config, policy = "baseline";
  fleet_sim::EvalOptions eval_options;
  eval->add_option("--config", eval_config,
                   "Simulator config (YAML); its observation has to be the state a --policy file "
                   "reads (without --config: the defaults, on that state)");
  eval->add_option(
          "--policy", policy,
          "a built-in policy (baseline, shift-schedule, gear-oracle, glide, gap-coast, calm-shift, "
          "lag, glide-wide, over-shift, no-brake) | a policy file | a training directory")
      ->capture_default_str();
  eval->add_option("--cycle", eval_options.cycle, "Cycle name, CSV path, or NAME+NAME")
      ->capture_default_str();
  eval->add_option("--runs", eval_options.runs, "Number of runs")
      ->capture_default_str()
      ->check(CLI::Range(1, 100000));
  eval->add_flag("--noise", eval_options.noise, "Add the lead-vehicle speed noise");
  eval->add_option("--seed", eval_options.seed, "Noise seed of run 0 (run k: seed + k)")
      ->capture_default_str();
  eval->add_option("--trace", eval_options.trace_path, "Write a per-step CSV of run 0");
  eval->add_option("--upshift-rpm", eval_options.upshift_rpm, "shift-schedule: upshift above")
      ->capture_default_str();
  eval->add_option("--downshift-rpm", eval_options.downshift_rpm, "shift-schedule: downshift below")
      ->capture_default_str();
  eval->add_option("--oracle-shift-cost", eval_options.oracle_shift_cost_g,
                   "gear-oracle: grams of fuel one shift is worth (default: the source's q_c * dt)");
  eval->add_flag("--dp-grid-error", eval_options.dp_grid_error,
                 "preview-dp: also solve run 0 at half the grid steps (its resolution error)");
  eval->add_flag("--json", as_json, "Print JSON");

  // rpl train
  CLI::App* train = app.add_subcommand("train", "Train an RL or RPL agent (the paper's protocol)");
  std::string agent_name, train_config, out_dir;
  bool resume = false;
  int train_cycles = 0;
  uint64_t train_seed = 0;
  train->add_option("--agent", agent_name, "rl | rpl (default: the config's, else rpl)");
  train->add_option("--config", train_config, "Training config (YAML)");
  train->add_option("--out", out_dir, "Output directory")->required();
  train->add_flag("--resume", resume, "Continue from DIR/checkpoint when there is one");
  train->add_option("--cycles", train_cycles, "Override the number of training cycles");
  train->add_option("--seed", train_seed, "Override the config's seed (> 0)");
  train->add_flag("--json", as_json, "Print one JSON object per cycle");
  int publish_every = -1;
  std::string train_serve;
  train
      ->add_option("--publish-every", publish_every,
                   "Publish the current policy every K updates and after each cycle to "
                   "DIR/policy_versions (overrides publish_every_updates; 0: off)")
      ->check(CLI::NonNegativeNumber);
  train->add_option("--serve", train_serve,
                    "Serve the published versions over gRPC on host:port while training "
                    "(port 0 picks one; the address is printed)");
  ServeSecurityFlags train_security;
  AddServeSecurityOptions(train, &train_security);

  // rpl bench
  CLI::App* bench = app.add_subcommand("bench", "Benchmarks");
  bench->require_subcommand(1);
  CLI::App* bench_sim = bench->add_subcommand("sim", "Simulator vehicle-steps per second");
  std::string bench_config;
  double min_time_s = 1.0;
  bench_sim->add_option("--config", bench_config, "Simulator config (YAML)");
  bench_sim->add_option("--min-time", min_time_s, "Seconds per benchmark")->capture_default_str();
  bench_sim->add_flag("--json", as_json, "Print JSON");
  CLI::App* bench_learner = bench->add_subcommand(
      "learner", "MPO learner updates per second, next to the same update in PyTorch");
  bench::LearnerBenchOptions learner_options;
  bool no_pytorch = false, require_pytorch = false;
  bench_learner->add_option("--min-time", learner_options.min_time_s, "Seconds per benchmark")
      ->capture_default_str();
  bench_learner
      ->add_option("--threads", learner_options.threads,
                   "Threads (PyTorch; Eigen only when built with RPL_OPENMP)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  bench_learner->add_option("--python", learner_options.pytorch_python,
                            "Interpreter with torch (default: $RPL_PYTHON, else /usr/bin/python3)");
  bench_learner->add_option("--reference", learner_options.pytorch_script,
                            "The PyTorch reference script (default: pytorch_mpo_reference.py "
                            "beside the binary or in the source tree)");
  bench_learner->add_flag("--no-pytorch", no_pytorch, "Time the Eigen learner only");
  bench_learner->add_flag("--require-pytorch", require_pytorch,
                          "Exit 1 if the PyTorch reference cannot run");
  bench_learner
      ->add_option("--batch-transitions", learner_options.batch_transitions,
                   "Transitions per update")
      ->capture_default_str();
  bench_learner
      ->add_option("--sequence-length", learner_options.sequence_length,
                   "Steps per replayed sequence")
      ->capture_default_str();
  bench_learner->add_option("--samples", learner_options.num_samples, "M, actions per state")
      ->capture_default_str();
  bench_learner
      ->add_option("--hidden", learner_options.hidden_sizes, "Hidden sizes, e.g. 256,256,256")
      ->delimiter(',')
      ->capture_default_str();
  bench_learner
      ->add_option("--critic-block", learner_options.critic_block_columns,
                   "Critic columns per block (0: the learner's default)")
      ->capture_default_str();
  bench_learner
      ->add_option("--pytorch-iterations", learner_options.pytorch_iterations,
                   "Timed PyTorch iterations (0: from --min-time)")
      ->capture_default_str();
  bench_learner->add_flag("--json", as_json, "Print JSON");

  // rpl bench replay
  CLI::App* bench_replay = bench->add_subcommand(
      "replay",
      "Replay service: DDS ingest from publisher processes, ddsperf, gRPC sampling to the learner");
  bench::ReplayBenchOptions replay_options;
  bool replay_no_ingest = false, replay_no_ddsperf = false, replay_no_sample = false;
  bench_replay->add_option("--publishers", replay_options.publishers, "Publisher processes")
      ->capture_default_str();
  bench_replay
      ->add_option("--vehicles", replay_options.vehicles_per_publisher, "Vehicles per publisher")
      ->capture_default_str();
  bench_replay->add_option("--chunk-steps", replay_options.chunk_steps, "Steps per DDS chunk")
      ->capture_default_str();
  bench_replay->add_option("--seconds", replay_options.ingest_seconds, "Seconds of publishing")
      ->capture_default_str();
  bench_replay->add_option("--table-size", replay_options.table_max_size,
                           "Sequences the ingest's table holds (oldest evicted)")
      ->capture_default_str();
  bench_replay->add_option("--max-take", replay_options.max_samples_per_take,
                           "Most DDS samples the ingest takes at once")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf", replay_options.ddsperf, "ddsperf binary")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf-size", replay_options.ddsperf_size, "ddsperf sample bytes")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf-seconds", replay_options.ddsperf_seconds, "ddsperf seconds")
      ->capture_default_str();
  bench_replay->add_option("--sample-seconds", replay_options.sample_seconds,
                           "Seconds of gRPC sampling")
      ->capture_default_str();
  bench_replay->add_option("--batch-transitions", replay_options.sample_batch_transitions,
                           "Transitions per sampled batch")
      ->capture_default_str();
  bench_replay->add_option("--domain", replay_options.domain_id,
                           "DDS domain id (0: one from the process id)")
      ->capture_default_str();
  bench_replay->add_option("--dds-config", replay_options.dds_config,
                           "Cyclone config file (default: a loopback-only one)");
  bench_replay->add_flag("--no-ingest", replay_no_ingest, "Skip the DDS ingest part");
  bench_replay->add_flag("--no-ddsperf", replay_no_ddsperf, "Skip the ddsperf part");
  bench_replay->add_flag("--no-sample", replay_no_sample, "Skip the gRPC sampling part");
  bench_replay->add_flag("--json", as_json, "Print JSON");
  // rpl bench replay-publisher: the child process of `rpl bench replay` (not for users).
  CLI::App* bench_publisher =
      bench->add_subcommand("replay-publisher", "A publisher process of `rpl bench replay`");
  bench_publisher->group("");  // hidden
  bench::ReplayPublisherOptions publisher_options;
  bench_publisher->add_option("--domain", publisher_options.domain_id)->required();
  bench_publisher->add_option("--topic", publisher_options.topic);
  bench_publisher->add_option("--index", publisher_options.index)->required();
  bench_publisher->add_option("--vehicles", publisher_options.vehicles);
  bench_publisher->add_option("--chunk-steps", publisher_options.chunk_steps);
  bench_publisher->add_option("--seconds", publisher_options.seconds);

  // rpl bench policy-api
  CLI::App* bench_policy = bench->add_subcommand(
      "policy-api", "Policy service: CheckForUpdate latency and rollout time to a fleet");
  bench::PolicyApiBenchOptions policy_options;
  bool policy_no_check = false, policy_no_rollout = false;
  bench_policy->add_option("--clients", policy_options.clients, "Simulated vehicles")
      ->capture_default_str();
  bench_policy->add_option("--channels", policy_options.channels,
                           "gRPC connections the vehicles share (0: one per vehicle)")
      ->capture_default_str();
  bench_policy->add_option("--seconds", policy_options.check_seconds,
                           "Seconds of CheckForUpdate calls")
      ->capture_default_str();
  bench_policy->add_option("--interval", policy_options.check_interval_s,
                           "Seconds between one vehicle's calls")
      ->capture_default_str();
  bench_policy->add_option("--rollouts", policy_options.rollouts, "New versions published")
      ->capture_default_str();
  bench_policy->add_option("--verify-threads", policy_options.verify_threads,
                           "Threads verifying received versions (0: the cores)")
      ->capture_default_str();
  bench_policy->add_option("--hidden", policy_options.hidden_sizes, "Actor hidden sizes")
      ->delimiter(',')
      ->capture_default_str();
  bench_policy->add_option("--client-window-kb", policy_options.client_window_kb,
                           "HTTP/2 stream window of the clients, KiB (0: gRPC's default)")
      ->capture_default_str();
  bench_policy->add_option("--client-max-frame-kb", policy_options.client_max_frame_kb,
                           "Largest HTTP/2 frame the clients accept, KiB (0: gRPC's default)")
      ->capture_default_str();
  bench_policy->add_flag("--memory-store", policy_options.memory_store,
                         "Keep the versions in memory (default: a temporary store directory)");
  bench_policy->add_flag("--no-check", policy_no_check, "Skip the CheckForUpdate part");
  bench_policy->add_flag("--no-rollout", policy_no_rollout, "Skip the rollout part");
  bench_policy->add_flag("--json", as_json, "Print JSON");

  // rpl bench fleet
  CLI::App* bench_fleet = bench->add_subcommand(
      "fleet",
      "Actor processes as deployed: vehicle-steps per second with residual inference, ingest at "
      "rpl-replay, CPU, loss");
  bench::FleetBenchOptions fleet_bench_options;
  bench_fleet->add_option("--actors", fleet_bench_options.actors, "rpl-actor processes")
      ->capture_default_str();
  bench_fleet
      ->add_option("--vehicles-per-actor", fleet_bench_options.vehicles_per_actor,
                   "Trucks per actor (one batched forward pass a step)")
      ->capture_default_str();
  bench_fleet->add_option("--hidden", fleet_bench_options.hidden_sizes, "Actor hidden sizes")
      ->delimiter(',')
      ->capture_default_str();
  bench_fleet->add_option("--chunk-steps", fleet_bench_options.chunk_steps, "Steps per DDS chunk")
      ->capture_default_str();
  bench_fleet
      ->add_option("--warmup-seconds", fleet_bench_options.warmup_seconds,
                   "Seconds driven after every actor applied version 1, before measuring")
      ->capture_default_str();
  bench_fleet->add_option("--seconds", fleet_bench_options.seconds, "Seconds measured")
      ->capture_default_str();
  bench_fleet
      ->add_option("--table-size", fleet_bench_options.table_max_size,
                   "Sequences rpl-replay holds (oldest evicted)")
      ->capture_default_str();
  bench_fleet->add_option("--seed", fleet_bench_options.seed, "Policy and actor seed")
      ->capture_default_str();
  bench_fleet->add_option("--bin-dir", fleet_bench_options.bin_dir,
                          "Where rpl-replay and rpl-actor are (default: beside rpl, the build tree)");
  bench_fleet->add_option("--domain", fleet_bench_options.domain_id,
                          "DDS domain id (0: one from the process id)")
      ->capture_default_str();
  bench_fleet->add_option("--dds-config", fleet_bench_options.dds_config,
                          "Cyclone config file (default: a loopback-only one)");
  bench_fleet->add_flag("--json", as_json, "Print JSON");

  // rpl inspect
  CLI::App* inspect = app.add_subcommand(
      "inspect", "Show the engine map (repaired, or resampled from VECTO data) or the cycles");
  std::string what = "engine", inspect_config;
  inspect->add_option("what", what, "engine | cycles")
      ->check(CLI::IsMember({"engine", "cycles"}))
      ->capture_default_str();
  inspect->add_option("--config", inspect_config, "Simulator config (YAML)");
  inspect->add_flag("--json", as_json, "Print JSON");

  // rpl serve-policy
  CLI::App* serve = app.add_subcommand(
      "serve-policy", "Publish a policy file (version 1) and serve it over gRPC until Ctrl-C");
  std::string serve_policy, listen = "127.0.0.1:0", store_dir;
  serve->add_option("--policy", serve_policy, "Policy file (.rplw) or training directory")
      ->required();
  serve->add_option("--listen", listen, "host:port; port 0 picks one (printed)")
      ->capture_default_str();
  serve->add_option("--store-dir", store_dir,
                    "Persist versions here and continue their numbering (default: memory only)");
  ServeSecurityFlags serve_security;
  AddServeSecurityOptions(serve, &serve_security);
  serve->add_flag("--json", as_json, "Print the bound address as JSON");

  // rpl fetch-policy
  CLI::App* fetch = app.add_subcommand("fetch-policy", "Download a policy version to a file");
  std::string fetch_server, vehicle, fetch_out;
  uint64_t fetch_version = 0;
  double fetch_timeout_s = 5.0;
  fetch->add_option("--server", fetch_server, "Policy server host:port")->required();
  fetch->add_option("--vehicle", vehicle, "This vehicle's id")->required();
  fetch->add_option("--out", fetch_out, "Policy file to write (for rpl eval --policy)")->required();
  fetch->add_option("--version", fetch_version, "A given version (default: the latest)");
  fetch->add_option("--timeout", fetch_timeout_s, "Seconds per call")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  TlsConfig fetch_tls;
  fetch->add_option("--tls-ca", fetch_tls.ca_file, "Over TLS: the fleet CA certificate (PEM)");
  fetch->add_option("--tls-cert", fetch_tls.cert_file,
                    "Over TLS: a client certificate of the fleet covering --vehicle (PEM)");
  fetch->add_option("--tls-key", fetch_tls.key_file, "Over TLS: its key (PEM)");
  std::vector<std::string> fetch_public_keys;
  fetch->add_option("--public-key", fetch_public_keys,
                    "Require a signature that verifies under this public key "
                    "(policy_signing_key.pub.pem of `rpl keygen`; repeatable)");
  fetch->add_flag("--json", as_json, "Print JSON");

  // rpl report
  CLI::App* report = app.add_subcommand(
      "report", "Figure 3, Figure 4 and Table 2 (PNG and Markdown) from training runs");
  cli::ReportOptions report_options;
  report->add_option("DIR", report_options.dir,
                     "An rpl train output directory, or a folder of them")
      ->required();
  report->add_option("--out", report_options.out_dir, "Output directory (default: DIR/report)");
  report->add_option("--config", report_options.sim_config,
                     "Simulator config (YAML); its observation has to be the state of every "
                     "run's policy (without --config: the defaults, each run on its own state)");
  report->add_option("--cycle", report_options.cycle, "Noise-free drive of Figure 4")
      ->capture_default_str();
  report->add_option("--window-start", report_options.window_start_s,
                     "Figure 4's window: start, seconds into the drive")
      ->capture_default_str();
  report->add_option("--window", report_options.window_length_s, "Figure 4's window length, s")
      ->capture_default_str();

  // rpl fleet up
  CLI::App* fleet = app.add_subcommand("fleet", "The distributed system on this machine");
  fleet->require_subcommand(1);
  CLI::App* fleet_up = fleet->add_subcommand(
      "up", "Start rpl-replay, rpl-learner and the actors on loopback; Ctrl-C stops them all");
  cli::FleetOptions fleet_options;
  fleet_up->add_option("--actors", fleet_options.actors, "Actor processes")
      ->capture_default_str()
      ->check(CLI::Range(1, 40));
  fleet_up->add_option("--vehicles-per-actor", fleet_options.vehicles_per_actor,
                       "Vehicles in each actor process")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  fleet_up->add_option("--config", fleet_options.config_path,
                       "Fleet config (YAML; see deploy/config/fleet.yaml)");
  fleet_up->add_option("--out", fleet_options.out_dir,
                       "Output directory (default: the config's out_dir, runs/fleet)");
  fleet_up->add_option("--duration", fleet_options.duration_s,
                       "Stop after this many seconds (default: until Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  fleet_up->add_option("--progress-every", fleet_options.progress_period_s,
                       "Seconds between progress lines")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  bool fleet_unsigned = false;
  fleet_up->add_flag(
      "--unsigned", fleet_unsigned,
      "Publish unsigned policies (default: sign with OUT/keys/policy_signing_key.pem)");
  fleet_up->add_flag("--prometheus", fleet_options.prometheus,
                     "Also start a Prometheus server scraping every process");
  fleet_up->add_option("--dashboard", fleet_options.dashboard_address,
                       "The web dashboard's HOST:PORT (port 0: a free port; off: no dashboard)")
      ->capture_default_str();

  // rpl keygen
  CLI::App* keygen =
      app.add_subcommand("keygen", "Make an Ed25519 policy signing key pair (docs/security.md)");
  std::string keygen_out;
  bool keygen_force = false;
  keygen
      ->add_option("--out", keygen_out,
                   "Directory for policy_signing_key.pem (0600) and policy_signing_key.pub.pem")
      ->required();
  keygen->add_flag("--force", keygen_force, "Replace an existing key");
  keygen->add_flag("--json", as_json, "Print JSON");

  // rpl policy rollback | list
  CLI::App* policy_cmd = app.add_subcommand("policy", "A learner's policy store");
  policy_cmd->require_subcommand(1);
  CLI::App* rollback = policy_cmd->add_subcommand(
      "rollback",
      "Publish a signed rollback to an earlier version's weights (stop the learner first)");
  std::string policy_store_dir, policy_key;
  uint64_t rollback_to = 0;
  rollback
      ->add_option("--store", policy_store_dir,
                   "The store directory (the learner's OUT_DIR/policy_versions)")
      ->required();
  rollback->add_option("--to", rollback_to, "The version whose weights the fleet goes back to")
      ->required()
      ->check(CLI::PositiveNumber);
  rollback->add_option("--key", policy_key, "The learner's signing key (policy_signing_key.pem)")
      ->required();
  rollback->add_flag("--json", as_json, "Print JSON");
  CLI::App* list = policy_cmd->add_subcommand("list", "List the versions of a store");
  list->add_option("--store", policy_store_dir, "The store directory")->required();
  list->add_option("--key", policy_key, "Verify every version's signature with this key");
  list->add_flag("--json", as_json, "Print JSON");
  fleet_up->add_flag("--insecure", fleet_options.insecure,
                     "Plaintext gRPC between the processes (default: mutual TLS with "
                     "certificates made under OUT/certs)");
  fleet_up->add_option("--fleet", fleet_options.fleet, "The fleet's name in its certificates")
      ->capture_default_str();

  // rpl certs
  CLI::App* certs = app.add_subcommand(
      "certs", "Development mode: make a fleet CA and the server and client certificates of a "
               "fleet (OpenSSL; keys 0600)");
  DevCertsOptions certs_options;
  int certs_actors = 0;
  certs->add_option("--out", certs_options.out_dir, "Directory for the PEM files")->required();
  certs->add_option("--fleet", certs_options.fleet, "The fleet's name")->required();
  certs->add_option("--actors", certs_actors,
                    "Actor client certificates for ids a0 ... a{N-1} (as `rpl fleet up` names "
                    "its actors)")
      ->check(CLI::NonNegativeNumber);
  certs->add_option("--actor-ids", certs_options.actor_ids,
                    "Further actor ids to issue certificates for (comma-separated)")
      ->delimiter(',');
  certs->add_option("--dns", certs_options.dns_names,
                    "Extra DNS names of the server certificate (comma-separated)")
      ->delimiter(',');
  certs->add_option("--ip", certs_options.ip_addresses,
                    "Extra IP addresses of the server certificate (comma-separated)")
      ->delimiter(',');
  certs->add_option("--days", certs_options.validity_days, "Validity of every certificate")
      ->capture_default_str();
  certs->add_flag("--force", certs_options.overwrite, "Replace an existing CA in --out");

  // rpl health
  CLI::App* health = app.add_subcommand(
      "health", "Probe a service (container / pod health checks): exit 0 healthy, 1 not");
  std::string health_grpc, health_metrics, health_service;
  double health_timeout_s = 3.0;
  health->add_option("--grpc", health_grpc,
                     "gRPC server host:port: grpc.health.v1 Check reports SERVING");
  health->add_option("--service", health_service,
                     "Service name for --grpc (default: the whole server)");
  health->add_option("--metrics", health_metrics,
                     "Metrics endpoint host:port: GET /metrics is 200");
  TlsConfig health_tls;
  health->add_option("--tls-ca", health_tls.ca_file,
                     "For --grpc over TLS: the fleet CA certificate (PEM)");
  health->add_option("--tls-cert", health_tls.cert_file,
                     "For --grpc over TLS: a client certificate of the fleet CA (PEM)");
  health->add_option("--tls-key", health_tls.key_file, "For --grpc over TLS: its key (PEM)");
  health->add_option("--tls-server-name", health_tls.server_name,
                     "For --grpc over TLS: the name the server certificate must carry "
                     "(default: the host of --grpc)");
  health->add_option("--timeout", health_timeout_s, "Seconds per probe")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int rc = app.exit(e);  // prints help or the error
    return rc == 0 ? 0 : 2;
  }
  if (eval->parsed()) return RunEval(eval_config, policy, eval_options, as_json);
  if (train->parsed()) {
    return RunTrain(agent_name, train_config, out_dir, resume, train_cycles, train_seed,
                    publish_every, train_serve, train_security, as_json);
  }
  if (bench_sim->parsed()) return RunBenchSim(bench_config, min_time_s, as_json);
  if (bench_learner->parsed()) {
    learner_options.skip_pytorch = no_pytorch;
    return RunBenchLearner(learner_options, require_pytorch, as_json);
  }
  if (bench_replay->parsed()) {
    replay_options.run_ingest = !replay_no_ingest;
    replay_options.run_ddsperf = !replay_no_ddsperf;
    replay_options.run_sample = !replay_no_sample;
    return PrintFigures(bench::RunReplayBench(replay_options), as_json);
  }
  if (bench_publisher->parsed()) return bench::RunReplayPublisher(publisher_options);
  if (bench_fleet->parsed()) {
    return PrintFigures(bench::RunFleetBench(fleet_bench_options), as_json);
  }
  if (bench_policy->parsed()) {
    policy_options.run_check = !policy_no_check;
    policy_options.run_rollout = !policy_no_rollout;
    return PrintFigures(bench::RunPolicyApiBench(policy_options), as_json);
  }
  if (inspect->parsed()) return RunInspect(what, inspect_config, as_json);
  if (serve->parsed())
    return RunServePolicy(serve_policy, listen, store_dir, serve_security, as_json);
  if (report->parsed()) {
    absl::Status s = cli::RunReport(report_options);
    if (!s.ok()) {
      std::fprintf(stderr, "rpl report: %s\n", std::string(s.message()).c_str());
      return absl::IsInvalidArgument(s) || absl::IsNotFound(s) ? 2 : 1;
    }
    return 0;
  }
  if (fleet_up->parsed()) {
    fleet_options.sign = !fleet_unsigned;
    absl::Status s = cli::RunFleet(fleet_options);
    if (!s.ok()) {
      std::fprintf(stderr, "rpl fleet up: %s\n", std::string(s.message()).c_str());
      return absl::IsInvalidArgument(s) || absl::IsNotFound(s) ? 2 : 1;
    }
    return 0;
  }
  if (keygen->parsed()) return RunKeygen(keygen_out, keygen_force, as_json);
  if (rollback->parsed()) {
    return RunPolicyRollback(policy_store_dir, rollback_to, policy_key, as_json);
  }
  if (list->parsed()) return RunPolicyList(policy_store_dir, policy_key, as_json);
  if (certs->parsed()) {
    std::vector<std::string> ids;
    for (int i = 0; i < certs_actors; ++i) ids.push_back("a" + std::to_string(i));
    ids.insert(ids.end(), certs_options.actor_ids.begin(), certs_options.actor_ids.end());
    certs_options.actor_ids = ids;
    absl::Status s = WriteDevCerts(certs_options);
    if (!s.ok()) {
      std::fprintf(stderr, "rpl certs: %s\n", std::string(s.message()).c_str());
      return absl::IsInvalidArgument(s) || absl::IsFailedPrecondition(s) ? 2 : 1;
    }
    std::printf("rpl certs: fleet %s CA, server, learner, operator and %zu actor certificates "
                "in %s\n",
                certs_options.fleet.c_str(), ids.size(), certs_options.out_dir.c_str());
    return 0;
  }
  if (health->parsed()) {
    if (health_grpc.empty() && health_metrics.empty()) {
      std::fprintf(stderr, "rpl health: give --grpc HOST:PORT and/or --metrics HOST:PORT\n");
      return 2;
    }
    const absl::Duration timeout = absl::Seconds(health_timeout_s);
    int rc = 0;
    if (!health_grpc.empty()) {
      absl::Status s = cli::CheckGrpcHealth(health_grpc, health_service, timeout, health_tls);
      std::printf("grpc %s: %s\n", health_grpc.c_str(),
                  s.ok() ? "SERVING" : std::string(s.message()).c_str());
      if (!s.ok()) rc = absl::IsInvalidArgument(s) ? 2 : 1;
    }
    if (!health_metrics.empty()) {
      absl::Status s = cli::CheckMetricsEndpoint(health_metrics, timeout);
      std::printf("metrics %s: %s\n", health_metrics.c_str(),
                  s.ok() ? "ok" : std::string(s.message()).c_str());
      if (!s.ok() && rc == 0) rc = absl::IsInvalidArgument(s) ? 2 : 1;
    }
    return rc;
  }
  if (fetch->parsed()) {
    return RunFetchPolicy(fetch_server, vehicle, fetch_out, fetch_version, fetch_timeout_s,
                          fetch_tls, fetch_public_keys, as_json);
  }
  return 2;
}
