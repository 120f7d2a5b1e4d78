// `rpl bench replay`: the replay service's two data paths, measured end to end.
//   (a) ingest: P publisher processes (each `rpl bench replay-publisher`, re-executed from this
//       binary) write ExperienceChunks of V vehicles each as fast as ExperienceWriter allows;
//       this process runs the ExperienceIngest into a Table (rate limiter off, FIFO eviction,
//       so nothing blocks) and counts the transitions it accepts per second, with the loss
//       accounting (missing and duplicate steps, steps written but never accepted).
//   (b) the raw middleware: Cyclone's own `ddsperf pub` -> `ddsperf sub` on the same loopback
//       configuration, samples per second at a given sample size.
//   (c) sampling to the learner: a ReplayService on 127.0.0.1:0 over a table of the learner's
//       layout, a ReplayClient streaming batches of `batch_transitions` transitions.
// Every figure is plain wall-clock timing after a warm-up; child processes and temporary files
// are removed before returning.
#ifndef RPL_BENCH_REPLAY_BENCH_H_
#define RPL_BENCH_REPLAY_BENCH_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace rpl::bench {

struct ReplayBenchOptions {
  // The `rpl` binary the publishers are started from (re-executed with
  // `bench replay-publisher`). Default: this process's own executable (/proc/self/exe).
  std::string rpl_binary;
  // (a) ingest.
  int publishers = 2;           // publisher processes
  int vehicles_per_publisher = 8;
  int chunk_steps = 100;        // steps per ExperienceChunk
  double ingest_seconds = 5.0;  // how long each publisher writes
  int64_t table_max_size = 100'000;  // sequences held (the oldest are evicted)
  int max_samples_per_take = 64;
  // (b) ddsperf.
  std::string ddsperf = "/usr/bin/ddsperf";  // empty: skip
  int ddsperf_size = 412;                     // bytes per sample
  double ddsperf_seconds = 5.0;
  // (c) sampling over gRPC.
  double sample_seconds = 5.0;
  int sample_batch_transitions = 3072;
  int sample_sequence_length = 16;
  int sample_width = 11;
  int64_t sample_table_sequences = 20'000;
  // Which parts run.
  bool run_ingest = true, run_ddsperf = true, run_sample = true;
  // DDS domain id; 0: one picked from the process id in 1..229.
  int domain_id = 0;
  // Cyclone configuration; empty: a loopback-only one written to a temporary file
  // (tests/dds_test_util.h's).
  std::string dds_config;

  absl::Status Validate() const;
};

// Runs the parts asked for and returns the figures (units in the names).
absl::StatusOr<nlohmann::json> RunReplayBench(const ReplayBenchOptions& options);

struct ReplayPublisherOptions {
  int domain_id = 0;
  std::string topic = "rpl_experience";
  int index = 0;  // vehicle ids are "pub<index>-veh<j>"
  int vehicles = 8;
  int chunk_steps = 100;
  double seconds = 5.0;
  double match_timeout_s = 20.0;
};

// The child side of (a), `rpl bench replay-publisher`: creates the writer, waits for the
// ingest to match, prints "ready" on stdout, waits for a line on stdin (the start signal),
// writes for `seconds`, waits for the acknowledgements and prints one JSON line with
// steps_written, chunks_written and write_seconds. Returns the exit code.
int RunReplayPublisher(const ReplayPublisherOptions& options);

}  // namespace rpl::bench

#endif  // RPL_BENCH_REPLAY_BENCH_H_
