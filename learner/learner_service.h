// rpl-learner: the learner of the distributed system as a service. It samples batches from the
// replay service (rpl-replay, over ReplayClient's Sample stream), makes MPO updates with the
// RPL residual gate exactly as `rpl train` does (LearnerCore, learner/learner_core.h), serves
// the published versions over the gRPC PolicyService, and exposes Prometheus metrics.
//
// Lifecycle of RunLearner():
//  1. Restores out_dir/checkpoint/ when it holds a checkpoint (networks, optimiser moments,
//     multipliers, update count, residual gate state, sampled-transition count); a corrupt,
//     missing or mismatched file is an error naming it.
//  2. Opens the PolicyStore over out_dir/policy_versions/ (numbering continues across
//     restarts) and publishes the current actor as the next version at once.
//  3. Starts the PolicyServer on listen_address and the MetricsServer on metrics_address.
//  4. Loops: a batch from the replay service -> LearnerCore::Update (publishing every
//     publish_every_updates) -> a checkpoint every checkpoint_every_updates. An unreachable or
//     restarted replay service is retried with exponential backoff (logged), never an error.
//  5. Ends when *stop is set (after the update in progress) or after max_updates updates:
//     writes a checkpoint, shuts the servers down and returns OK.
//
// Metrics (on the MetricsServer, besides the policy API's of PolicyServerOptions):
//   rpl_learner_updates_total               MPO updates (counted on from the checkpoint)
//   rpl_learner_updates_per_second          updates per second over the last ~10 s
//   rpl_learner_critic_loss                 the latest update's critic loss
//   rpl_learner_critic_loss_ema             its moving average (the residual gate's)
//   rpl_learner_temperature                 the E-step temperature eta
//   rpl_learner_kl_multiplier{which}        the M-step KL multipliers: mean, std, gear
//   rpl_learner_policy_version              the newest published version
//   rpl_learner_residual_active             1 when the published policy applies its residual
//   rpl_learner_sampled_transitions_total   transitions learnt from (sequences x (L - 1))
//   rpl_learner_replay_retries_total        failed replay connections / streams retried
// UpdateStats carries no policy loss, so none is exported.
#ifndef RPL_LEARNER_LEARNER_SERVICE_H_
#define RPL_LEARNER_LEARNER_SERVICE_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "learner/learner_core.h"
#include "learner/mpo_learner.h"
#include "policy/controller.h"

namespace rpl::learner {

struct LearnerConfig {
  policy::AgentKind agent = policy::AgentKind::kRpl;
  std::string replay_address;                   // required: the ReplayService, host:port
  std::string listen_address = "127.0.0.1:0";   // the PolicyService (port 0: a free port)
  std::string metrics_address = "127.0.0.1:0";  // the Prometheus endpoint
  std::string out_dir = "runs/learner";         // checkpoint/ and policy_versions/
  // The Ed25519 private key (PEM, mode 0600; `rpl keygen` makes one) that signs every
  // published version (docs/security.md). Relative paths are taken from the working directory,
  // as out_dir. Empty (the default): versions are published unsigned.
  std::string signing_key_path;
  // The fleet whose certificates the PolicyService serves (PolicyServerOptions::fleet);
  // required with TLS.
  std::string fleet;
  // Transport security of both ends (common/tls.h): the PolicyService presents tls.cert, the
  // replay client presents tls.client_cert (else tls.cert).
  TlsConfig tls = {};
  // Transitions per update, drawn as ceil(batch_transitions / (sequence_length - 1))
  // sequences of sequence_length steps, as `rpl train` draws them.
  int batch_transitions = 3072;
  int sequence_length = 16;  // must equal the replay service's
  int publish_every_updates = 100;
  int checkpoint_every_updates = 1000;
  int64_t max_updates = 0;             // 0: until stopped
  GateOptions gate;  // the residual gate (learner/learner_core.h; keys as rpl train's)
  uint64_t seed = 1;
  policy::ControllerConfig controller;
  MpoConfig mpo;
  fleet_sim::SimConfig sim;  // the truck: the controller's number of gears
  // Backoff between attempts to reach the replay service: doubling from the first to the max.
  absl::Duration replay_retry_initial = absl::Milliseconds(100);
  absl::Duration replay_retry_max = absl::Seconds(5);

  // InvalidArgument naming the first bad field.
  absl::Status Validate() const;
  // Sequences per update batch, and the transitions asked of the replay service for them
  // (the service wants sequences x sequence_length).
  int sequences_per_batch() const {
    return (batch_transitions + sequence_length - 2) / (sequence_length - 1);
  }
};

// Reads a YAML file with the keys above (replay_retry_* are not configurable) and sections
// tls, controller, mpo and sim; the TLS files named are loaded and checked (errors name them). Unknown keys are rejected; errors name the file, line and field.
absl::StatusOr<LearnerConfig> LoadLearnerConfig(const std::string& path);

// What RunLearner reports as it goes; every callback is optional and called from the calling
// thread.
struct LearnerCallbacks {
  // The PolicyService's and the metrics endpoint's bound "host:port", once serving.
  std::function<void(const std::string& address)> on_listening;
  std::function<void(const std::string& address)> on_metrics;
  // After each published version (the one at start included).
  std::function<void(uint64_t version, int64_t update)> on_published;
  // After each checkpoint written.
  std::function<void(int64_t update)> on_checkpoint;
  // Log lines (restores, replay retries, shutdown); default: stderr with "rpl-learner: ".
  std::function<void(const std::string& line)> on_log;
};

// Runs the learner (see the lifecycle above) until *stop (may be null) is set or max_updates.
// Errors: a bad config (InvalidArgument), a corrupt or mismatched checkpoint (naming the
// file), addresses that cannot be bound (Unavailable), a failed update or write.
absl::Status RunLearner(const LearnerConfig& config, const std::atomic<bool>* stop,
                        const LearnerCallbacks& callbacks = {});

// The checkpoint directory inside out_dir.
std::string LearnerCheckpointDir(const std::string& out_dir);

}  // namespace rpl::learner

#endif  // RPL_LEARNER_LEARNER_SERVICE_H_
