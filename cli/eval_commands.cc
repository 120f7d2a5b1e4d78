// rpl eval (one Table 2 row) and rpl train (the paper's protocol).
#include <pthread.h>
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "cli/commands.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/eval.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "learner/train.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

using nlohmann::json;

int RunEval(const std::string& config_path, const std::string& policy,
            fleet_sim::EvalOptions options, bool as_json) {
  auto config = LoadConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  absl::StatusOr<fleet_sim::EvalResult> r;
  if (fleet_sim::ParseBuiltinPolicy(policy, &options.policy)) {
    if (options.sample_actions) {
      return Fail(absl::InvalidArgumentError(
          "--sample: " + policy + " is a built-in rule with no distribution to draw from"));
    }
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
              {"sampled", options.sample_actions},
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
    std::printf("cycle %s, policy %s, %d run(s)%s%s\n", r->cycle.c_str(), r->policy.c_str(),
                r->runs, options.noise ? " with lead-vehicle noise" : "",
                options.sample_actions ? ", actions sampled" : "");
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

}  // namespace

void AddEvalCommands(CLI::App& app, Commands* commands) {
  static bool as_json = false;
  // rpl eval
  CLI::App* eval = app.add_subcommand("eval", "Evaluate a policy: one Table 2 row");
  static std::string eval_config, policy = "baseline";
  static fleet_sim::EvalOptions eval_options;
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
  eval->add_option(
      "--oracle-shift-cost", eval_options.oracle_shift_cost_g,
      "gear-oracle: grams of fuel one shift is worth (default: the source's q_c * dt)");
  eval->add_flag("--dp-grid-error", eval_options.dp_grid_error,
                 "preview-dp: also solve run 0 at half the grid steps (its resolution error)");
  eval->add_flag("--sample", eval_options.sample_actions,
                 "a learned policy: draw its actions (as its training drives do) instead of "
                 "taking its mode");
  eval->add_flag("--json", as_json, "Print JSON");

  // rpl train
  CLI::App* train = app.add_subcommand("train", "Train an RL or RPL agent (the paper's protocol)");
  static std::string agent_name, train_config, out_dir;
  static bool resume = false;
  static int train_cycles = 0;
  static uint64_t train_seed = 0;
  train->add_option("--agent", agent_name, "rl | rpl (default: the config's, else rpl)");
  train->add_option("--config", train_config, "Training config (YAML)");
  train->add_option("--out", out_dir, "Output directory")->required();
  train->add_flag("--resume", resume, "Continue from DIR/checkpoint when there is one");
  train->add_option("--cycles", train_cycles, "Override the number of training cycles");
  train->add_option("--seed", train_seed, "Override the config's seed (> 0)");
  train->add_flag("--json", as_json, "Print one JSON object per cycle");
  static int publish_every = -1;
  static std::string train_serve;
  train
      ->add_option("--publish-every", publish_every,
                   "Publish the current policy every K updates and after each cycle to "
                   "DIR/policy_versions (overrides publish_every_updates; 0: off)")
      ->check(CLI::NonNegativeNumber);
  train->add_option("--serve", train_serve,
                    "Serve the published versions over gRPC on host:port while training "
                    "(port 0 picks one; the address is printed)");
  static ServeSecurityFlags train_security;
  AddServeSecurityOptions(train, &train_security);

  commands->Add(eval, [] { return RunEval(eval_config, policy, eval_options, as_json); });
  commands->Add(train, [] {
    return RunTrain(agent_name, train_config, out_dir, resume, train_cycles, train_seed,
                    publish_every, train_serve, train_security, as_json);
  });
}

}  // namespace rpl::cli
