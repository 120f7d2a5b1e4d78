// A stand-alone driver for RunLearnerBench until `rpl bench learner` is wired in cli/:
//   build/bench/learner_bench [--threads N] [--min-time S] [--batch 3072] [--samples 40]
//                             [--hidden 256,256,256] [--skip-pytorch] [--python PATH]
// Prints LearnerBenchResultToJson() on one line.
#include <cstdio>
#include <iostream>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "bench/learner_bench.h"

int main(int argc, char** argv) {
  rpl::bench::LearnerBenchOptions o;
  std::string hidden = "256,256,256";
  CLI::App app("MPO learner update: Eigen vs PyTorch");
  app.add_option("--threads", o.threads, "Threads (Eigen needs OpenMP)")->capture_default_str();
  app.add_option("--min-time", o.min_time_s, "Seconds per benchmark")->capture_default_str();
  app.add_option("--batch", o.batch_transitions, "States per update")->capture_default_str();
  app.add_option("--sequence-length", o.sequence_length, "L")->capture_default_str();
  app.add_option("--samples", o.num_samples, "M")->capture_default_str();
  app.add_option("--obs-size", o.obs_size, "Observation size")->capture_default_str();
  app.add_option("--critic-block", o.critic_block_columns, "Critic columns per block (0: default)");
  app.add_option("--hidden", hidden, "Hidden sizes")->capture_default_str();
  app.add_option("--python", o.pytorch_python, "Interpreter with torch")->capture_default_str();
  app.add_flag("--skip-pytorch", o.skip_pytorch, "Eigen only");
  CLI11_PARSE(app, argc, argv);
  o.hidden_sizes.clear();
  for (absl::string_view h : absl::StrSplit(hidden, ',')) {
    int64_t v;
    if (!absl::SimpleAtoi(h, &v)) {
      std::cerr << "bad --hidden " << hidden << "\n";
      return 2;
    }
    o.hidden_sizes.push_back(v);
  }
  auto r = rpl::bench::RunLearnerBench(o);
  if (!r.ok()) {
    std::cerr << r.status() << "\n";
    return 1;
  }
  std::cout << rpl::bench::LearnerBenchResultToJson(*r) << std::endl;
  return 0;
}
