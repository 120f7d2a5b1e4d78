// rpl bench: the simulator, the learner, the replay service, the policy API and the fleet.

#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "bench/fleet_bench.h"
#include "bench/learner_bench.h"
#include "bench/policy_api_bench.h"
#include "bench/replay_bench.h"
#include "bench/sim_bench.h"
#include "cli/commands.h"
#include "cli/fleet.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

using nlohmann::json;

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

// Every bench subcommand's --json.
bool& AsJson() {
  static bool as_json = false;
  return as_json;
}

// rpl bench sim
void AddBenchSim(CLI::App* bench, Commands* commands) {
  bool& as_json = AsJson();
  CLI::App* bench_sim = bench->add_subcommand("sim", "Simulator vehicle-steps per second");
  static std::string bench_config;
  static double min_time_s = 1.0;
  bench_sim->add_option("--config", bench_config, "Simulator config (YAML)");
  bench_sim->add_option("--min-time", min_time_s, "Seconds per benchmark")->capture_default_str();
  bench_sim->add_flag("--json", as_json, "Print JSON");
  commands->Add(bench_sim, [] { return RunBenchSim(bench_config, min_time_s, AsJson()); });
}

// rpl bench learner
void AddBenchLearner(CLI::App* bench, Commands* commands) {
  bool& as_json = AsJson();
  CLI::App* bench_learner = bench->add_subcommand(
      "learner", "MPO learner updates per second, next to the same update in PyTorch");
  static bench::LearnerBenchOptions learner_options;
  static bool no_pytorch = false, require_pytorch = false;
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
  commands->Add(bench_learner, [] {
    learner_options.skip_pytorch = no_pytorch;
    return RunBenchLearner(learner_options, require_pytorch, AsJson());
  });
}

// rpl bench replay, and its publisher processes
void AddBenchReplay(CLI::App* bench, Commands* commands) {
  bool& as_json = AsJson();
  // rpl bench replay
  CLI::App* bench_replay = bench->add_subcommand(
      "replay",
      "Replay service: DDS ingest from publisher processes, ddsperf, gRPC sampling to the learner");
  static bench::ReplayBenchOptions replay_options;
  static bool replay_no_ingest = false, replay_no_ddsperf = false, replay_no_sample = false;
  bench_replay->add_option("--publishers", replay_options.publishers, "Publisher processes")
      ->capture_default_str();
  bench_replay
      ->add_option("--vehicles", replay_options.vehicles_per_publisher, "Vehicles per publisher")
      ->capture_default_str();
  bench_replay->add_option("--chunk-steps", replay_options.chunk_steps, "Steps per DDS chunk")
      ->capture_default_str();
  bench_replay->add_option("--seconds", replay_options.ingest_seconds, "Seconds of publishing")
      ->capture_default_str();
  bench_replay
      ->add_option("--table-size", replay_options.table_max_size,
                   "Sequences the ingest's table holds (oldest evicted)")
      ->capture_default_str();
  bench_replay
      ->add_option("--max-take", replay_options.max_samples_per_take,
                   "Most DDS samples the ingest takes at once")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf", replay_options.ddsperf, "ddsperf binary")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf-size", replay_options.ddsperf_size, "ddsperf sample bytes")
      ->capture_default_str();
  bench_replay->add_option("--ddsperf-seconds", replay_options.ddsperf_seconds, "ddsperf seconds")
      ->capture_default_str();
  bench_replay
      ->add_option("--sample-seconds", replay_options.sample_seconds, "Seconds of gRPC sampling")
      ->capture_default_str();
  bench_replay
      ->add_option("--batch-transitions", replay_options.sample_batch_transitions,
                   "Transitions per sampled batch")
      ->capture_default_str();
  bench_replay
      ->add_option("--domain", replay_options.domain_id,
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
  static bench::ReplayPublisherOptions publisher_options;
  bench_publisher->add_option("--domain", publisher_options.domain_id)->required();
  bench_publisher->add_option("--topic", publisher_options.topic);
  bench_publisher->add_option("--index", publisher_options.index)->required();
  bench_publisher->add_option("--vehicles", publisher_options.vehicles);
  bench_publisher->add_option("--chunk-steps", publisher_options.chunk_steps);
  bench_publisher->add_option("--seconds", publisher_options.seconds);
  commands->Add(bench_replay, [] {
    replay_options.run_ingest = !replay_no_ingest;
    replay_options.run_ddsperf = !replay_no_ddsperf;
    replay_options.run_sample = !replay_no_sample;
    return PrintFigures(bench::RunReplayBench(replay_options), AsJson());
  });
  commands->Add(bench_publisher, [] { return bench::RunReplayPublisher(publisher_options); });
}

// rpl bench policy-api
void AddBenchPolicyApi(CLI::App* bench, Commands* commands) {
  bool& as_json = AsJson();
  // rpl bench policy-api
  CLI::App* bench_policy = bench->add_subcommand(
      "policy-api", "Policy service: CheckForUpdate latency and rollout time to a fleet");
  static bench::PolicyApiBenchOptions policy_options;
  static bool policy_no_check = false, policy_no_rollout = false;
  bench_policy->add_option("--clients", policy_options.clients, "Simulated vehicles")
      ->capture_default_str();
  bench_policy
      ->add_option("--channels", policy_options.channels,
                   "gRPC connections the vehicles share (0: one per vehicle)")
      ->capture_default_str();
  bench_policy
      ->add_option("--seconds", policy_options.check_seconds, "Seconds of CheckForUpdate calls")
      ->capture_default_str();
  bench_policy
      ->add_option("--interval", policy_options.check_interval_s,
                   "Seconds between one vehicle's calls")
      ->capture_default_str();
  bench_policy->add_option("--rollouts", policy_options.rollouts, "New versions published")
      ->capture_default_str();
  bench_policy
      ->add_option("--verify-threads", policy_options.verify_threads,
                   "Threads verifying received versions (0: the cores)")
      ->capture_default_str();
  bench_policy->add_option("--hidden", policy_options.hidden_sizes, "Actor hidden sizes")
      ->delimiter(',')
      ->capture_default_str();
  bench_policy
      ->add_option("--client-window-kb", policy_options.client_window_kb,
                   "HTTP/2 stream window of the clients, KiB (0: gRPC's default)")
      ->capture_default_str();
  bench_policy
      ->add_option("--client-max-frame-kb", policy_options.client_max_frame_kb,
                   "Largest HTTP/2 frame the clients accept, KiB (0: gRPC's default)")
      ->capture_default_str();
  bench_policy->add_flag("--memory-store", policy_options.memory_store,
                         "Keep the versions in memory (default: a temporary store directory)");
  bench_policy->add_flag("--no-check", policy_no_check, "Skip the CheckForUpdate part");
  bench_policy->add_flag("--no-rollout", policy_no_rollout, "Skip the rollout part");
  bench_policy->add_flag("--json", as_json, "Print JSON");
  commands->Add(bench_policy, [] {
    policy_options.run_check = !policy_no_check;
    policy_options.run_rollout = !policy_no_rollout;
    return PrintFigures(bench::RunPolicyApiBench(policy_options), AsJson());
  });
}

// rpl bench fleet
void AddBenchFleet(CLI::App* bench, Commands* commands) {
  bool& as_json = AsJson();
  // rpl bench fleet
  CLI::App* bench_fleet = bench->add_subcommand(
      "fleet",
      "Actor processes as deployed: vehicle-steps per second with residual inference, ingest at "
      "rpl-replay, CPU, loss");
  static bench::FleetBenchOptions fleet_bench_options;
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
  bench_fleet->add_option(
      "--bin-dir", fleet_bench_options.bin_dir,
      "Where rpl-replay and rpl-actor are (default: beside rpl, the build tree)");
  bench_fleet
      ->add_option("--domain", fleet_bench_options.domain_id,
                   "DDS domain id (0: one from the process id)")
      ->capture_default_str();
  bench_fleet->add_option("--dds-config", fleet_bench_options.dds_config,
                          "Cyclone config file (default: a loopback-only one)");
  bench_fleet->add_flag("--json", as_json, "Print JSON");
  commands->Add(bench_fleet,
                [] { return PrintFigures(bench::RunFleetBench(fleet_bench_options), AsJson()); });
}

}  // namespace

void AddBenchCommands(CLI::App& app, Commands* commands) {
  CLI::App* bench = app.add_subcommand("bench", "Benchmarks");
  bench->require_subcommand(1);
  AddBenchSim(bench, commands);
  AddBenchLearner(bench, commands);
  AddBenchReplay(bench, commands);
  AddBenchPolicyApi(bench, commands);
  AddBenchFleet(bench, commands);
}

}  // namespace rpl::cli
