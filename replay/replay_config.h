// rpl-replay's settings (deploy/config/replay.yaml documents every key): the config, its
// validation and its loader, apart from the process so that tests and the fuzzer use them.
#ifndef RPL_REPLAY_REPLAY_CONFIG_H_
#define RPL_REPLAY_REPLAY_CONFIG_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/tls.h"

namespace rpl::replay {

struct ReplayConfig {
  std::string listen_address = "127.0.0.1:0";
  std::string metrics_address = "127.0.0.1:0";  // empty: no metrics endpoint
  int domain_id = 0;                            // dds.domain_id
  std::string topic = "rpl_experience";         // dds.topic
  int max_pending_chunks = 1024;                // dds.max_pending_chunks
  int max_held_chunks = 256;                    // dds.max_held_chunks
  double hold_timeout_s = 10.0;                 // dds.hold_timeout_s
  std::string agent = "rpl";                    // rl: 4 observation floats, rpl: 6 (paper state)
  // The agents' state (SimConfig::observation): paper, or eco_assist (3 floats more).
  std::string observation = "eco_assist";
  int sequence_length = 16;
  double discount = 0.99;
  int max_size = 1'000'000;    // table.max_size
  uint64_t seed = 0;           // table.seed
  int min_size_to_sample = 1;  // rate_limiter.*
  double samples_per_insert = 0.0;
  double error_buffer = 0.0;
  std::string checkpoint_path;  // checkpoint.path; empty: no checkpoints
  double checkpoint_period_s = 300.0;
  std::string durability_dir;  // durability.dir; empty: no write-ahead log
  std::string fsync = "every_chunk";
  int fsync_interval_ms = 100;
  int segment_mb = 64;
  TlsConfig tls;  // the tls section (common/tls.h)

  // Floats per observation, as policy/controller.h ObservationSize gives them.
  int obs_size() const;
  // OK, or InvalidArgument whose message starts with the dotted field
  // ("dds.domain_id: 231 is outside 0..230").
  absl::Status Validate() const;
};

// Reads and validates the YAML file at `path`: NotFound if it cannot be read, InvalidArgument
// naming the file, line and field otherwise (an unknown key, a wrong type, a bad value), or a
// TLS file that cannot be read.
absl::StatusOr<ReplayConfig> LoadReplayConfig(const std::string& path);

// One line for --check-config and the log: addresses, DDS, table, checkpoint, durability, TLS.
std::string ReplayConfigSummary(const ReplayConfig& c);

}  // namespace rpl::replay

#endif  // RPL_REPLAY_REPLAY_CONFIG_H_
