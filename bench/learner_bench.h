// `rpl bench learner`: updates per second of the MPO learner (learner/mpo_learner.h) at the
// paper's shapes, measured with Google Benchmark, next to the same update written in PyTorch
// (bench/pytorch_mpo_reference.py) with the same shapes and thread count, timed in the same run.
//
// What is timed:
//  - "update": MpoLearner::Update() on one fixed, synthetic but well-formed SequenceBatch
//    (random observations, actions drawn from the learner's policy with their log-probs as the
//    behaviour log-probs, random rewards, discount 0.99). Everything Update() does is inside:
//    target actor, M samples per state, target critic on all N*M samples, Retrace, critic
//    Adam step, E-step, M-step, actor Adam step, dual Adam step.
//  - "critic_forward": the target critic alone on N*M (state, sampled action) columns, in the
//    learner's column blocks (MpoConfig::critic_block_columns): the largest single cost.
//
// Threads: `threads` is handed to Eigen::setNbThreads() for the Eigen side and to the PyTorch
// script's --threads (torch.set_num_threads, OMP_NUM_THREADS, OPENBLAS_NUM_THREADS). Eigen runs
// its matrix products on more than one thread only when the code is built with OpenMP;
// `eigen_threads` in the result reports what Eigen actually used (1 without OpenMP).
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
  // States per update, N = num_sequences * sequence_length; num_sequences is
  // batch_transitions / sequence_length rounded up (3072 / 16 = 192 sequences).
  int batch_transitions = 3072;
  int sequence_length = 16;                             // L = T + 1 replayed steps
  int num_samples = 40;                                 // M actions sampled per state
  std::vector<int64_t> hidden_sizes = {256, 256, 256};  // actor and critic torsos
  int obs_size = 6;                                     // the RPL agent's observation
  // Columns per target-critic block, for both sides; 0: MpoConfig's default (16384).
  int critic_block_columns = 0;
  // Threads for Eigen (effective only with OpenMP, see above) and for PyTorch. Default 1.
  int threads = 1;
  double min_time_s = 2.0;  // Google Benchmark's minimum time per Eigen benchmark
  // The PyTorch reference: run as `pytorch_python pytorch_script --batch-transitions ...`.
  std::string pytorch_python = "/usr/bin/python3";
  std::string pytorch_script;  // empty: bench/pytorch_mpo_reference.py of this source tree
  bool skip_pytorch = false;
  // The PyTorch script's timed iterations (after pytorch_warmup untimed ones); 0: chosen by
  // the script from min_time_s.
  int pytorch_iterations = 0;
  int pytorch_warmup = 2;
  uint64_t seed = 1;
};

struct LearnerBenchResult {
  // Shapes actually used.
  int num_sequences = 0;
  int sequence_length = 0;
  int batch_transitions = 0;  // num_sequences * sequence_length
  int num_samples = 0;
  int obs_size = 0;
  std::vector<int64_t> hidden_sizes;
  int64_t critic_samples = 0;  // batch_transitions * num_samples columns per critic forward
  int critic_block_columns = 0;
  int threads = 0;             // requested
  int eigen_threads = 0;       // Eigen::nbThreads() during the run
  bool openmp = false;         // built with OpenMP

  // Ours (Eigen).
  double updates_per_s = 0.0;
  double ms_per_update = 0.0;
  long update_iterations = 0;
  double critic_forward_ms = 0.0;  // target critic on critic_samples columns
  long critic_forward_iterations = 0;

  // PyTorch reference, when pytorch_ran.
  bool pytorch_ran = false;
  std::string pytorch_not_run_reason;  // set when !pytorch_ran
  double pytorch_updates_per_s = 0.0;
  double pytorch_ms_per_update = 0.0;
  double pytorch_critic_forward_ms = 0.0;
  int pytorch_threads = 0;
  std::string torch_version;
  // updates_per_s / pytorch_updates_per_s (> 1: ours is faster); 0 when PyTorch did not run.
  double speedup_vs_pytorch = 0.0;
};

// Runs the benchmark. InvalidArgument for bad options (sizes < 1, min_time_s <= 0); a missing
// or failing PyTorch is not an error: the Eigen figures come back with pytorch_ran = false and
// the reason in pytorch_not_run_reason.
absl::StatusOr<LearnerBenchResult> RunLearnerBench(const LearnerBenchOptions& options);

// The result as one JSON object (the recommended `rpl bench learner --json` output):
// {"benchmark": "learner", "shapes": {...}, "threads", "eigen_threads", "openmp",
//  "eigen": {"updates_per_s", "ms_per_update", "iterations", "critic_forward_ms"},
//  "pytorch": {"ran", "reason", "updates_per_s", "ms_per_update", "critic_forward_ms",
//              "threads", "torch_version"}, "speedup_vs_pytorch"}
std::string LearnerBenchResultToJson(const LearnerBenchResult& result);

}  // namespace rpl::bench

#endif  // RPL_BENCH_LEARNER_BENCH_H_
