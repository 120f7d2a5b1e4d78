#include "bench/learner_bench.h"

#include <benchmark/benchmark.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <random>

#include "Eigen/Core"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"
#include "learner/mpo_learner.h"
#include "nlohmann/json.hpp"
#include "policy/dense_kernel.h"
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
// observation and the clipped torque (the critic values the three gears at once).
Eigen::MatrixXf CriticInputs(const SequenceBatch& batch, const StepLayout& lay, int m,
                             uint64_t seed) {
  const int n = batch.num_sequences * batch.length;
  std::mt19937_64 gen(seed);
  std::normal_distribution<float> torque(0.0f, 0.3f);
  Eigen::MatrixXf x = Eigen::MatrixXf::Zero(lay.obs_size + 1, int64_t(n) * m);
  for (int c = 0; c < n; ++c) {
    const float* step = &batch.data[size_t(c) * lay.width()];
    for (int j = 0; j < m; ++j) {
      auto col = x.col(int64_t(c) * m + j);
      for (int k = 0; k < lay.obs_size; ++k) col(k) = step[k];
      col(lay.obs_size) = std::clamp(torque(gen), -1.0f, 1.0f);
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

// The script's answer: its last output line that parses as a JSON object.
bool LastJsonLine(const std::string& out, nlohmann::json* j) {
  size_t end = out.size();
  while (end > 0) {
    size_t start = out.rfind('\n', end - 1);
    start = start == std::string::npos ? 0 : start + 1;
    if (start < end && out[start] == '{') {
      *j = nlohmann::json::parse(out.substr(start, end - start), nullptr,
                                 /*allow_exceptions=*/false);
      if (j->is_object()) return true;
    }
    end = start == 0 ? 0 : start - 1;
  }
  return false;
}

// Runs the PyTorch reference and fills the pytorch_* fields (pytorch_status always).
void RunPytorch(const LearnerBenchOptions& o, LearnerBenchResult* r) {
  r->pytorch_python = o.pytorch_python.empty() ? DefaultPythonInterpreter() : o.pytorch_python;
  r->pytorch_script = o.pytorch_script.empty() ? FindPytorchReference() : o.pytorch_script;
  std::error_code ec;
  if (!std::filesystem::exists(r->pytorch_python, ec)) {
    r->pytorch_status = "no_python";
    r->pytorch_not_run_reason = absl::StrCat("Python interpreter ", r->pytorch_python,
                                             " not found (set RPL_PYTHON or --python)");
    return;
  }
  if (r->pytorch_script.empty() || !std::filesystem::exists(r->pytorch_script, ec)) {
    r->pytorch_status = "no_script";
    r->pytorch_not_run_reason =
        r->pytorch_script.empty()
            ? std::string(
                  "pytorch_mpo_reference.py not found beside the executable or in the "
                  "source tree")
            : absl::StrCat(r->pytorch_script, " not found");
    return;
  }
  std::string cmd = absl::StrCat(
      ShellQuote(r->pytorch_python), " ", ShellQuote(r->pytorch_script), " --batch-transitions ",
      r->batch_transitions, " --sequence-length ", r->sequence_length, " --num-samples ",
      r->num_samples, " --obs-size ", r->obs_size, " --hidden ",
      absl::StrJoin(r->hidden_sizes, ","), " --threads ", o.threads, " --min-time ", o.min_time_s,
      " --iterations ", o.pytorch_iterations, " --warmup ", o.pytorch_warmup, " --critic-block ",
      r->critic_block_columns, " --seed ", o.seed, " 2>&1");
  std::fflush(stdout);
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) {
    r->pytorch_status = "failed";
    r->pytorch_not_run_reason = absl::StrCat("cannot start: ", cmd);
    return;
  }
  std::string out;
  char buf[4096];
  size_t got;
  while ((got = std::fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, got);
  const int status = pclose(p);
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  auto tail = [&] { return out.size() > 600 ? out.substr(out.size() - 600) : out; };
  nlohmann::json j;
  if (!LastJsonLine(out, &j)) {
    r->pytorch_status = "failed";
    r->pytorch_not_run_reason = absl::StrCat("exit code ", code, ", no JSON: ", tail());
    return;
  }
  if (j.contains("error")) {
    r->pytorch_status = j.value("missing", std::string()) == "torch" ? "no_torch" : "failed";
    r->pytorch_not_run_reason = j["error"].is_string() ? j["error"].get<std::string>() : tail();
    return;
  }
  r->pytorch_updates_per_s = j.value("updates_per_s", 0.0);
  r->pytorch_ms_per_update = j.value("ms_per_update", 0.0);
  r->pytorch_update_iterations = j.value("update_iterations", 0L);
  r->pytorch_estep_critic_forward_ms = j.value("estep_critic_forward_ms", 0.0);
  r->pytorch_threads = j.value("threads", 0);
  r->torch_version = j.value("torch_version", std::string());
  r->pytorch_blas = j.value("blas", std::string());
  r->pytorch_blas_library = j.value("blas_library", std::string());
  r->pytorch_blas_optimised =
      r->pytorch_blas == "openblas" || r->pytorch_blas == "mkl" || r->pytorch_blas == "blis";
  // The script must have run the shapes asked for.
  const bool same_shapes = j.value("num_sequences", 0) == r->num_sequences &&
                           j.value("sequence_length", 0) == r->sequence_length &&
                           j.value("num_samples", 0) == r->num_samples &&
                           j.value("estep_critic_samples", int64_t{0}) == r->estep_critic_samples;
  if (code != 0 || !same_shapes || !(r->pytorch_updates_per_s > 0) ||
      !std::isfinite(r->pytorch_updates_per_s) || !(r->pytorch_estep_critic_forward_ms > 0)) {
    r->pytorch_status = "failed";
    r->pytorch_not_run_reason =
        absl::StrCat("exit code ", code, same_shapes ? "" : ", other shapes", ": ", tail());
    return;
  }
  r->pytorch_ran = true;
  r->pytorch_status = "ran";
  r->speedup_vs_pytorch = r->updates_per_s / r->pytorch_updates_per_s;
  r->estep_critic_forward_speedup_vs_pytorch =
      r->pytorch_estep_critic_forward_ms / r->estep_critic_forward_ms;
  r->meets_goal =
      r->pytorch_blas_optimised && r->speedup_vs_pytorch >= kLearnerGoalSpeedupVsPytorch;
}

}  // namespace

std::string DefaultPythonInterpreter() {
  const char* env = std::getenv("RPL_PYTHON");
  return env != nullptr && *env != '\0' ? std::string(env) : std::string("/usr/bin/python3");
}

std::string FindPytorchReference() {
  namespace fs = std::filesystem;
  constexpr char kName[] = "pytorch_mpo_reference.py";
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec && !exe.empty()) {
    const fs::path dir = exe.parent_path();
    for (const fs::path& p : {dir / kName, dir / ".." / "bench" / kName,
                              dir / ".." / "share" / "rpl-powertrain" / kName}) {
      if (fs::is_regular_file(p, ec)) return p.lexically_normal().string();
    }
  }
  if (fs::is_regular_file(RPL_BENCH_PYTORCH_SCRIPT, ec)) return RPL_BENCH_PYTORCH_SCRIPT;
  return std::string();
}

namespace {

// The run's shape, before any timing.
LearnerBenchResult Describe(const LearnerBenchOptions& o) {
  LearnerBenchResult r;
  r.sequence_length = o.sequence_length;
  // As learner/train.cc draws a batch: sequences of sequence_length - 1 transitions.
  r.num_sequences = (o.batch_transitions + o.sequence_length - 2) / (o.sequence_length - 1);
  r.batch_transitions = o.batch_transitions;
  r.num_states = r.num_sequences * r.sequence_length;
  r.num_samples = o.num_samples;
  r.obs_size = o.obs_size;
  r.hidden_sizes = o.hidden_sizes;
  r.update_critic_samples = int64_t(r.num_states) * o.num_samples;
  r.estep_critic_samples = int64_t(r.batch_transitions) * o.num_samples;
  r.threads = o.threads;
#ifdef _OPENMP
  r.openmp = true;
#endif
  r.dense_kernel = policy::DenseKernelAvailable();

  return r;
}

// The timed figures of the Google Benchmark run into *r.
void ReadFigures(const CollectingReporter& reporter, LearnerBenchResult* result) {
  LearnerBenchResult& r = *result;
  for (const auto& f : reporter.figures) {
    if (f.name.starts_with("learner/update")) {
      r.ms_per_update = 1e3 * f.seconds_per_iteration;
      r.updates_per_s = f.seconds_per_iteration > 0 ? 1.0 / f.seconds_per_iteration : 0.0;
      r.update_iterations = f.iterations;
    } else if (f.name.starts_with("learner/estep_critic_forward")) {
      r.estep_critic_forward_ms = 1e3 * f.seconds_per_iteration;
      r.estep_critic_forward_iterations = f.iterations;
    } else if (f.name.starts_with("learner/eigen_estep_critic_forward")) {
      r.eigen_estep_critic_forward_ms = 1e3 * f.seconds_per_iteration;
    }
  }
}

}  // namespace

absl::StatusOr<LearnerBenchResult> RunLearnerBench(const LearnerBenchOptions& o) {
  if (o.batch_transitions < 1 || o.sequence_length < 2 || o.num_samples < 1 || o.obs_size < 1 ||
      o.threads < 1 || !(o.min_time_s > 0) || o.hidden_sizes.empty() ||
      o.critic_block_columns < 0 || o.pytorch_iterations < 0 || o.pytorch_warmup < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "learner bench: need batch_transitions >= 1 (", o.batch_transitions,
        "), sequence_length >= 2 (", o.sequence_length, "), num_samples >= 1 (", o.num_samples,
        "), obs_size >= 1 (", o.obs_size, "), threads >= 1 (", o.threads, "), min_time_s > 0 (",
        o.min_time_s, "), critic_block_columns >= 0 (", o.critic_block_columns,
        "), hidden sizes and non-negative PyTorch iterations"));
  }
  LearnerBenchResult r = Describe(o);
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
  const Eigen::MatrixXf critic_x = CriticInputs(batch, learner->layout(), o.num_samples, o.seed)
                                       .leftCols(r.estep_critic_samples);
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
  auto update = [&](benchmark::State& state) {
    for (auto _ : state) {
      auto st = learner->Update(batch);
      if (!st.ok()) {
        update_status = st.status();
        state.SkipWithError("Update failed");
        break;
      }
      benchmark::DoNotOptimize(st->critic_loss);
    }
  };
  // As MpoLearner::EvaluateCritic does it: block by block into reused buffers.
  auto estep_critic_forward = [&](benchmark::State& state) {
    Eigen::VectorXf q(critic_x.cols());
    Eigen::MatrixXf out, scratch;
    for (auto _ : state) {
      for (int64_t k0 = 0; k0 < critic_x.cols(); k0 += block) {
        const int64_t cols = std::min(block, critic_x.cols() - k0);
        critic.PredictInto(critic_x.middleCols(k0, cols), &out, &scratch);
        q.segment(k0, cols) = out.row(0).transpose();
      }
      benchmark::DoNotOptimize(q.data());
      benchmark::ClobberMemory();
    }
  };
  benchmark::RegisterBenchmark("learner/update", update)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RegisterBenchmark("learner/estep_critic_forward", estep_critic_forward)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  // The same forward on Eigen's general products (policy/dense_kernel.h off): what the kernel
  // buys, in the same run.
  auto estep_critic_forward_eigen = [&](benchmark::State& state) {
    policy::SetDenseKernelEnabled(false);
    estep_critic_forward(state);
    policy::SetDenseKernelEnabled(true);
  };
  if (r.dense_kernel) {
    benchmark::RegisterBenchmark("learner/eigen_estep_critic_forward", estep_critic_forward_eigen)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  CollectingReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::ClearRegisteredBenchmarks();
  Eigen::setNbThreads(previous_threads);
  RETURN_IF_ERROR(update_status);

  ReadFigures(reporter, &r);
  if (r.update_iterations == 0 || r.estep_critic_forward_iterations == 0) {
    return absl::InternalError("learner bench: Google Benchmark reported no runs");
  }

  if (o.skip_pytorch) {
    r.pytorch_status = "skipped";
    r.pytorch_not_run_reason = "skipped (skip_pytorch)";
  } else {
    RunPytorch(o, &r);
  }
  return r;
}

std::string LearnerBenchResultToJson(const LearnerBenchResult& r) {
  nlohmann::json j = {
      {"benchmark", "learner"},
      {"updates_per_s", r.updates_per_s},
      {"ms_per_update", r.ms_per_update},
      {"estep_critic_forward_ms", r.estep_critic_forward_ms},
      {"pytorch_updates_per_s", r.pytorch_updates_per_s},
      {"pytorch_ms_per_update", r.pytorch_ms_per_update},
      {"pytorch_estep_critic_forward_ms", r.pytorch_estep_critic_forward_ms},
      {"speedup_vs_pytorch", r.speedup_vs_pytorch},
      {"estep_critic_forward_speedup_vs_pytorch", r.estep_critic_forward_speedup_vs_pytorch},
      {"goal_speedup_vs_pytorch", kLearnerGoalSpeedupVsPytorch},
      {"meets_goal", r.meets_goal},
      {"update_iterations", r.update_iterations},
      {"estep_critic_forward_iterations", r.estep_critic_forward_iterations},
      {"shapes",
       {{"batch_transitions", r.batch_transitions},
        {"num_sequences", r.num_sequences},
        {"sequence_length", r.sequence_length},
        {"num_states", r.num_states},
        {"num_samples", r.num_samples},
        {"obs_size", r.obs_size},
        {"hidden_sizes", r.hidden_sizes},
        {"update_critic_samples", r.update_critic_samples},
        {"estep_critic_samples", r.estep_critic_samples},
        {"critic_block_columns", r.critic_block_columns}}},
      {"threads", r.threads},
      {"eigen_threads", r.eigen_threads},
      {"openmp", r.openmp},
      {"dense_kernel", r.dense_kernel},
      {"eigen_estep_critic_forward_ms", r.eigen_estep_critic_forward_ms},
      {"pytorch",
       {{"ran", r.pytorch_ran},
        {"status", r.pytorch_status},
        {"reason", r.pytorch_not_run_reason},
        {"python", r.pytorch_python},
        {"script", r.pytorch_script},
        {"torch_version", r.torch_version},
        {"blas", r.pytorch_blas},
        {"blas_library", r.pytorch_blas_library},
        {"blas_optimised", r.pytorch_blas_optimised},
        {"threads", r.pytorch_threads},
        {"update_iterations", r.pytorch_update_iterations}}}};
  return j.dump();
}

}  // namespace rpl::bench
