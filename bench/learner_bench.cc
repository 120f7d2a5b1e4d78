#include "bench/learner_bench.h"

#include <benchmark/benchmark.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <random>

#include "Eigen/Core"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"
#include "learner/mpo_learner.h"
#include "nlohmann/json.hpp"
#include "policy/hybrid_policy.h"
#include "policy/mlp.h"

#ifndef RPL_BENCH_PYTORCH_SCRIPT
#define RPL_BENCH_PYTORCH_SCRIPT "bench/pytorch_mpo_reference.py"
#endif

namespace rpl::bench {
namespace {

using learner::MpoConfig;
using learner::MpoLearner;
using learner::SequenceBatch;
using learner::StepLayout;

// Keeps the mean wall time per iteration of each run instead of printing it.
class CollectingReporter : public benchmark::BenchmarkReporter {
 public:
  struct Figure {
    std::string name;
    double seconds_per_iteration = 0.0;
    long iterations = 0;
  };
  bool ReportContext(const Context&) override { return true; }
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type != Run::RT_Iteration || r.iterations <= 0) continue;
      figures.push_back({r.run_name.str(), r.real_accumulated_time / double(r.iterations),
                         static_cast<long>(r.iterations)});
    }
  }
  std::vector<Figure> figures;
};

// A replayed batch as the actors would send it: observations uniform in [-1, 1], actions drawn
// from the learner's own policy at those observations with their log-probabilities as the
// behaviour log-probs (so Retrace's importance weights start near 1), rewards ~ N(-1, 0.5),
// discount 0.99 everywhere (no terminals).
SequenceBatch SyntheticBatch(const MpoLearner& l, int sequences, int length, uint64_t seed) {
  const StepLayout& lay = l.layout();
  const int n = sequences * length;
  std::mt19937_64 gen(seed);
  std::uniform_real_distribution<float> uni(-1.0f, 1.0f);
  std::normal_distribution<float> rew(-1.0f, 0.5f);
  Eigen::MatrixXf obs(lay.obs_size, n);
  for (int c = 0; c < n; ++c) {
    for (int k = 0; k < lay.obs_size; ++k) obs(k, c) = uni(gen);
  }
  policy::HybridDistribution d = l.Policy(obs);
  policy::PolicyRng rng(seed + 1);
  SequenceBatch b;
  b.num_sequences = sequences;
  b.length = length;
  b.data.assign(size_t(n) * lay.width(), 0.0f);
  for (int c = 0; c < n; ++c) {  // c = s * length + t, the layout's step order
    float* step = &b.data[size_t(c) * lay.width()];
    for (int k = 0; k < lay.obs_size; ++k) step[k] = obs(k, c);
    policy::HybridAction a = policy::Sample(d, c, rng);
    step[lay.torque()] = static_cast<float>(a.torque);
    step[lay.gear()] = static_cast<float>(a.gear);
    step[lay.reward()] = rew(gen);
    step[lay.discount()] = 0.99f;
    step[lay.log_prob()] = static_cast<float>(d.LogProb(c, a.torque, a.gear));
  }
  return b;
}

// Critic input columns for N*M samples, laid out like MpoLearner's EvaluateCritic: the state's
// observation, the clipped torque, the one-hot gear.
Eigen::MatrixXf CriticInputs(const SequenceBatch& batch, const StepLayout& lay, int m,
                             uint64_t seed) {
  const int n = batch.num_sequences * batch.length;
  std::mt19937_64 gen(seed);
  std::normal_distribution<float> torque(0.0f, 0.3f);
  std::uniform_int_distribution<int> gear(0, policy::kNumGearActions - 1);
  Eigen::MatrixXf x = Eigen::MatrixXf::Zero(lay.obs_size + 4, int64_t(n) * m);
  for (int c = 0; c < n; ++c) {
    const float* step = &batch.data[size_t(c) * lay.width()];
    for (int j = 0; j < m; ++j) {
      auto col = x.col(int64_t(c) * m + j);
      for (int k = 0; k < lay.obs_size; ++k) col(k) = step[k];
      col(lay.obs_size) = std::clamp(torque(gen), -1.0f, 1.0f);
      col(lay.obs_size + 1 + gear(gen)) = 1.0f;
    }
  }
  return x;
}

std::string ShellQuote(const std::string& s) {
  std::string out = "'";
  for (char ch : s) {
    if (ch == '\'') {
      out += "'\\''";
    } else {
      out += ch;
    }
  }
  return out + "'";
}

// Runs the PyTorch reference and fills the pytorch_* fields, or pytorch_not_run_reason.
void RunPytorch(const LearnerBenchOptions& o, LearnerBenchResult* r) {
  const std::string script =
      o.pytorch_script.empty() ? std::string(RPL_BENCH_PYTORCH_SCRIPT) : o.pytorch_script;
  std::error_code ec;
  if (!std::filesystem::exists(o.pytorch_python, ec)) {
    r->pytorch_not_run_reason = absl::StrCat(o.pytorch_python, " not found");
    return;
  }
  if (!std::filesystem::exists(script, ec)) {
    r->pytorch_not_run_reason = absl::StrCat(script, " not found");
    return;
  }
  std::string cmd = absl::StrCat(
      ShellQuote(o.pytorch_python), " ", ShellQuote(script),
      " --batch-transitions ", r->batch_transitions, " --sequence-length ", r->sequence_length,
      " --num-samples ", r->num_samples, " --obs-size ", r->obs_size, " --hidden ",
      absl::StrJoin(r->hidden_sizes, ","), " --threads ", o.threads, " --min-time ",
      o.min_time_s, " --iterations ", o.pytorch_iterations, " --warmup ", o.pytorch_warmup,
      " --critic-block ", r->critic_block_columns, " --seed ", o.seed, " 2>&1");
  std::fflush(stdout);
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) {
    r->pytorch_not_run_reason = absl::StrCat("cannot start: ", cmd);
    return;
  }
  std::string out;
  char buf[4096];
  size_t got;
  while ((got = std::fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, got);
  const int status = pclose(p);
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  // The script's answer is its last line that parses as a JSON object.
  nlohmann::json j;
  bool parsed = false;
  size_t end = out.size();
  while (end > 0 && !parsed) {
    size_t start = out.rfind('\n', end - 1);
    start = start == std::string::npos ? 0 : start + 1;
    std::string line = out.substr(start, end - start);
    if (!line.empty() && line[0] == '{') {
      j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
      parsed = j.is_object();
    }
    end = start == 0 ? 0 : start - 1;
  }
  auto tail = [&] { return out.size() > 600 ? out.substr(out.size() - 600) : out; };
  if (!parsed) {
    r->pytorch_not_run_reason = absl::StrCat("exit code ", code, ", no JSON: ", tail());
    return;
  }
  if (j.contains("error")) {
    r->pytorch_not_run_reason = j["error"].get<std::string>();
    return;
  }
  if (code != 0 || !j.contains("updates_per_s")) {
    r->pytorch_not_run_reason = absl::StrCat("exit code ", code, ": ", tail());
    return;
  }
  r->pytorch_ran = true;
  r->pytorch_updates_per_s = j.value("updates_per_s", 0.0);
  r->pytorch_ms_per_update = j.value("ms_per_update", 0.0);
  r->pytorch_critic_forward_ms = j.value("critic_forward_ms", 0.0);
  r->pytorch_threads = j.value("threads", 0);
  r->torch_version = j.value("torch_version", std::string());
  if (r->pytorch_updates_per_s > 0) {
    r->speedup_vs_pytorch = r->updates_per_s / r->pytorch_updates_per_s;
  }
}

}  // namespace

absl::StatusOr<LearnerBenchResult> RunLearnerBench(const LearnerBenchOptions& o) {
  if (o.batch_transitions < 1 || o.sequence_length < 2 || o.num_samples < 1 ||
      o.obs_size < 1 || o.threads < 1 || !(o.min_time_s > 0) || o.hidden_sizes.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "learner bench: need batch_transitions >= 1 (", o.batch_transitions,
        "), sequence_length >= 2 (", o.sequence_length, "), num_samples >= 1 (", o.num_samples,
        "), obs_size >= 1 (", o.obs_size, "), threads >= 1 (", o.threads,
        "), min_time_s > 0 (", o.min_time_s, ") and hidden sizes"));
  }
  LearnerBenchResult r;
  r.sequence_length = o.sequence_length;
  r.num_sequences = (o.batch_transitions + o.sequence_length - 1) / o.sequence_length;
  r.batch_transitions = r.num_sequences * r.sequence_length;
  r.num_samples = o.num_samples;
  r.obs_size = o.obs_size;
  r.hidden_sizes = o.hidden_sizes;
  r.critic_samples = int64_t(r.batch_transitions) * o.num_samples;
  r.threads = o.threads;
#ifdef _OPENMP
  r.openmp = true;
#endif

  MpoConfig config;
  config.hidden_sizes = o.hidden_sizes;
  config.num_samples = o.num_samples;
  config.seed = o.seed;
  if (o.critic_block_columns > 0) config.critic_block_columns = o.critic_block_columns;
  r.critic_block_columns = config.critic_block_columns;
  // The RPL agent: residual actor (zero-initialised output layer).
  ASSIGN_OR_RETURN(std::unique_ptr<MpoLearner> learner,
                   MpoLearner::Create(o.obs_size, config, /*residual=*/true));
  const SequenceBatch batch = SyntheticBatch(*learner, r.num_sequences, r.sequence_length, o.seed);
  RETURN_IF_ERROR(learner->Update(batch).status());  // shape check, and one warm-up update
  const policy::Mlp critic = learner->critic();
  const Eigen::MatrixXf critic_x = CriticInputs(batch, learner->layout(), o.num_samples, o.seed);
  const int64_t block = config.critic_block_columns;

  const int previous_threads = Eigen::nbThreads();
  Eigen::setNbThreads(o.threads);
  r.eigen_threads = Eigen::nbThreads();

  std::string min_time = absl::StrCat("--benchmark_min_time=", o.min_time_s);
  const char* argv[] = {"rpl-bench", min_time.c_str()};
  int argc = 2;
  benchmark::Initialize(&argc, const_cast<char**>(argv));
  benchmark::ClearRegisteredBenchmarks();
  absl::Status update_status;
  benchmark::RegisterBenchmark("learner/update", [&](benchmark::State& state) {
    for (auto _ : state) {
      auto st = learner->Update(batch);
      if (!st.ok()) {
        update_status = st.status();
        state.SkipWithError("Update failed");
        break;
      }
      benchmark::DoNotOptimize(st->critic_loss);
    }
  })->Unit(benchmark::kMillisecond)->UseRealTime();
  benchmark::RegisterBenchmark("learner/critic_forward", [&](benchmark::State& state) {
    for (auto _ : state) {
      for (int64_t k0 = 0; k0 < critic_x.cols(); k0 += block) {
        const int64_t cols = std::min(block, critic_x.cols() - k0);
        Eigen::MatrixXf q = critic.Predict(critic_x.middleCols(k0, cols));
        benchmark::DoNotOptimize(q.data());
      }
    }
  })->Unit(benchmark::kMillisecond)->UseRealTime();
  CollectingReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::ClearRegisteredBenchmarks();
  Eigen::setNbThreads(previous_threads);
  RETURN_IF_ERROR(update_status);

  for (const auto& f : reporter.figures) {
    if (f.name.starts_with("learner/update")) {
      r.ms_per_update = 1e3 * f.seconds_per_iteration;
      r.updates_per_s = f.seconds_per_iteration > 0 ? 1.0 / f.seconds_per_iteration : 0.0;
      r.update_iterations = f.iterations;
    } else if (f.name.starts_with("learner/critic_forward")) {
      r.critic_forward_ms = 1e3 * f.seconds_per_iteration;
      r.critic_forward_iterations = f.iterations;
    }
  }
  if (r.update_iterations == 0 || r.critic_forward_iterations == 0) {
    return absl::InternalError("learner bench: Google Benchmark reported no runs");
  }

  if (o.skip_pytorch) {
    r.pytorch_not_run_reason = "skipped (skip_pytorch)";
  } else {
    RunPytorch(o, &r);
  }
  return r;
}

std::string LearnerBenchResultToJson(const LearnerBenchResult& r) {
  nlohmann::json j = {
      {"benchmark", "learner"},
      {"shapes",
       {{"num_sequences", r.num_sequences},
        {"sequence_length", r.sequence_length},
        {"batch_transitions", r.batch_transitions},
        {"num_samples", r.num_samples},
        {"obs_size", r.obs_size},
        {"hidden_sizes", r.hidden_sizes},
        {"critic_samples", r.critic_samples},
        {"critic_block_columns", r.critic_block_columns}}},
      {"threads", r.threads},
      {"eigen_threads", r.eigen_threads},
      {"openmp", r.openmp},
      {"eigen",
       {{"updates_per_s", r.updates_per_s},
        {"ms_per_update", r.ms_per_update},
        {"iterations", r.update_iterations},
        {"critic_forward_ms", r.critic_forward_ms}}},
      {"pytorch",
       {{"ran", r.pytorch_ran},
        {"reason", r.pytorch_not_run_reason},
        {"updates_per_s", r.pytorch_updates_per_s},
        {"ms_per_update", r.pytorch_ms_per_update},
        {"critic_forward_ms", r.pytorch_critic_forward_ms},
        {"threads", r.pytorch_threads},
        {"torch_version", r.torch_version}}},
      {"speedup_vs_pytorch", r.speedup_vs_pytorch}};
  return j.dump();
}

}  // namespace rpl::bench
