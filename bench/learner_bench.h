// `rpl bench learner`: updates per second of the MPO learner (learner/mpo_learner.h) at the
// paper's settings, measured with Google Benchmark, next to the same update written in PyTorch
// (bench/pytorch_mpo_reference.py) with the same shapes and thread count, timed in the same run.
//
// Shapes (the paper's, as `rpl train` draws them, learner/train.cc): a batch of
// batch_transitions = 3072 transitions drawn as sequences of sequence_length = 16 steps
// (15 transitions each), so ceil(3072 / 15) = 205 sequences and N = 205 * 16 = 3280 states;
// M = 40 actions sampled per state; 3 x 256 ReLU MLPs for the actor and the critic; one thread.
//
// What is timed:
//  - "update": MpoLearner::Update() on one fixed, synthetic but well-formed SequenceBatch
//    (random observations, actions drawn from the learner's policy with their log-probs as the
//    behaviour log-probs, random rewards, discount 0.99). Everything Update() does is inside:
//    target actor, M samples per state, target critic on all N * M samples, Retrace, critic
//    Adam step, E-step, M-step, actor Adam step, dual Adam step.
//  - "estep_critic_forward": the target critic alone on batch_transitions * M
//    (state, sampled action) columns (3072 x 40 = 122,880), in the learner's column blocks
//    (MpoConfig::critic_block_columns): the largest single cost of an update.
//
// Threads: `threads` is handed to Eigen::setNbThreads() for the Eigen side and to the PyTorch
// script's --threads (torch.set_num_threads, OMP_NUM_THREADS, OPENBLAS_NUM_THREADS). Eigen runs
// its matrix products on more than one thread only when the code is built with OpenMP;
// `eigen_threads` in the result reports what Eigen actually used (1 without OpenMP).
//
// The PyTorch reference runs as a child process: `python script --batch-transitions ...`, with
// python = LearnerBenchOptions::pytorch_python, else $RPL_PYTHON, else /usr/bin/python3 (Debian's
// python3-torch is installed for the system interpreter). A missing interpreter or a missing
// torch is not an error: the Eigen figures come back with pytorch_status naming what is missing.
// The script reports which BLAS torch loaded (`pytorch_blas`): Debian's python3-torch uses whatever
// libblas.so.3 the system provides, and with the reference (netlib) BLAS its update is about 20
// times slower than with OpenBLAS (docs/benchmarks.md); `apt-get install libopenblas0-pthread`
// gives a representative reference. The goal (meets_goal) counts only against an optimised BLAS.
//
// Not thread-safe (Google Benchmark's registry is global): one call at a time.
#ifndef RPL_BENCH_LEARNER_BENCH_H_
#define RPL_BENCH_LEARNER_BENCH_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace rpl::bench {

struct LearnerBenchOptions {
  // Transitions per update, drawn as ceil(batch_transitions / (sequence_length - 1)) sequences
  // of sequence_length steps, as `rpl train` does (3072 / 15 -> 205 sequences).
  int batch_transitions = 3072;
  int sequence_length = 16;                             // L = T + 1 replayed steps
  int num_samples = 40;                                 // M actions sampled per state
  std::vector<int64_t> hidden_sizes = {256, 256, 256};  // actor and critic torsos
  int obs_size = 6;                                     // the RPL agent's observation
  // Columns per target-critic block, for both sides; 0: MpoConfig's default.
  int critic_block_columns = 0;
  // Threads for Eigen (effective only with OpenMP, see above) and for PyTorch. Default 1.
  int threads = 1;
  double min_time_s = 2.0;  // minimum time per benchmark, both sides
  // The PyTorch reference. Empty pytorch_python: DefaultPythonInterpreter(); empty
  // pytorch_script: FindPytorchReference().
  std::string pytorch_python;
  std::string pytorch_script;
  bool skip_pytorch = false;
  // The PyTorch script's timed iterations (after pytorch_warmup untimed ones); 0: chosen by
  // the script from min_time_s.
  int pytorch_iterations = 0;
  int pytorch_warmup = 1;
  uint64_t seed = 1;
};

struct LearnerBenchResult {
  // Shapes actually used.
  int num_sequences = 0;
  int sequence_length = 0;
  int batch_transitions = 0;  // as asked; the batch holds num_sequences * (sequence_length - 1)
  int num_states = 0;         // num_sequences * sequence_length
  int num_samples = 0;
  int obs_size = 0;
  std::vector<int64_t> hidden_sizes;
  int64_t update_critic_samples = 0;  // num_states * num_samples: the target critic per update
  int64_t estep_critic_samples = 0;   // batch_transitions * num_samples: estep_critic_forward
  int critic_block_columns = 0;
  int threads = 0;        // requested
  int eigen_threads = 0;  // Eigen::nbThreads() during the run
  bool openmp = false;    // built with OpenMP
  // The networks' products ran on policy/dense_kernel.h (an AVX-512 build); then
  // eigen_estep_critic_forward_ms times estep_critic_forward on Eigen's products instead.
  bool dense_kernel = false;
  double eigen_estep_critic_forward_ms = 0.0;

  // Ours (Eigen).
  double updates_per_s = 0.0;
  double ms_per_update = 0.0;
  long update_iterations = 0;
  double estep_critic_forward_ms = 0.0;  // target critic on estep_critic_samples columns
  long estep_critic_forward_iterations = 0;

  // PyTorch reference. pytorch_status: "ran"; "skipped" (skip_pytorch); "no_python" (the
  // interpreter does not exist); "no_torch" (it cannot import torch); "no_script" (the
  // reference script was not found); "failed" (it ran and failed: pytorch_not_run_reason).
  bool pytorch_ran = false;  // pytorch_status == "ran"
  std::string pytorch_status;
  std::string pytorch_not_run_reason;  // set when !pytorch_ran
  std::string pytorch_python;          // the interpreter used
  std::string pytorch_script;          // the script used
  double pytorch_updates_per_s = 0.0;
  double pytorch_ms_per_update = 0.0;
  long pytorch_update_iterations = 0;
  double pytorch_estep_critic_forward_ms = 0.0;
  int pytorch_threads = 0;
  std::string torch_version;
  std::string pytorch_blas;             // "openblas", "mkl", "reference (netlib)" or "unknown"
  std::string pytorch_blas_library;     // the shared object torch's products run in
  bool pytorch_blas_optimised = false;  // openblas, mkl or blis: a representative reference
  // updates_per_s / pytorch_updates_per_s (> 1: ours is faster); 0 when PyTorch did not run.
  double speedup_vs_pytorch = 0.0;
  // pytorch_estep_critic_forward_ms / estep_critic_forward_ms; 0 when PyTorch did not run.
  double estep_critic_forward_speedup_vs_pytorch = 0.0;
  // PyTorch ran with an optimised BLAS and speedup_vs_pytorch >= kLearnerGoalSpeedupVsPytorch.
  bool meets_goal = false;
};

// The interpreter for the PyTorch reference: $RPL_PYTHON when set and not empty, else
// /usr/bin/python3.
std::string DefaultPythonInterpreter();

// bench/pytorch_mpo_reference.py: the first that exists of, beside the running executable,
// DIR/pytorch_mpo_reference.py, DIR/../bench/pytorch_mpo_reference.py (the build tree: the build
// copies it into build/bench/) and DIR/../share/rpl-powertrain/pytorch_mpo_reference.py; else the
// source tree this binary was built from. Empty if none exists.
std::string FindPytorchReference();

// Runs the benchmark. InvalidArgument for bad options (sizes < 1, sequence_length < 2,
// min_time_s <= 0); a missing or failing PyTorch is not an error: the Eigen figures come back
// with pytorch_ran = false and the reason in pytorch_not_run_reason.
absl::StatusOr<LearnerBenchResult> RunLearnerBench(const LearnerBenchOptions& options);

// The result as one JSON object (the `rpl bench learner --json` output): the figures at the top
// level, named with their units (updates_per_s, ms_per_update, estep_critic_forward_ms,
// pytorch_updates_per_s, pytorch_ms_per_update, pytorch_estep_critic_forward_ms,
// speedup_vs_pytorch, estep_critic_forward_speedup_vs_pytorch, goal_speedup_vs_pytorch,
// meets_goal), then "shapes", the thread counts and "pytorch" (ran, status, reason, python,
// script, torch_version, blas, blas_library, blas_optimised, threads, update_iterations).
std::string LearnerBenchResultToJson(const LearnerBenchResult& result);

// The speedup over the PyTorch reference that the learner is meant to reach.
inline constexpr double kLearnerGoalSpeedupVsPytorch = 2.0;

}  // namespace rpl::bench

#endif  // RPL_BENCH_LEARNER_BENCH_H_
