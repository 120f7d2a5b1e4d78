// The stepping loop of RunActor (actor/actor.h), internal to the actor library: the class,
// the vehicles' state and the seeds. actor.cc starts and stops it; actor_loop.cc holds the
// parts of one step.
#ifndef RPL_ACTOR_ACTOR_LOOP_H_
#define RPL_ACTOR_ACTOR_LOOP_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "actor/actor_config.h"
#include "actor/actor_metrics.h"
#include "actor/experience_writer.h"
#include "actor/policy_watcher.h"
#include "actor/telemetry_writer.h"
#include "common/metrics.h"
#include "fleet_sim/fleet.h"
#include "policy/acting.h"
#include "policy/agent_policy.h"
#include "policy/fleet_observation.h"

namespace rpl::actor::internal {

// Seeds (splitmix64 of a combination): the actor's, vehicle i's episode e (lead noise) and
// vehicle i's action sampling.
uint64_t ActorSeed(uint64_t seed, const std::string& actor_id);
uint64_t EpisodeSeed(uint64_t actor_seed, int i, uint64_t e);
uint64_t SamplingSeed(uint64_t actor_seed, int i);

// `line` to `print`, or to stdout (flushed) without one.
void PrintLine(const std::function<void(const std::string&)>& print, const std::string& line);

inline bool Stopped(const std::atomic<bool>* stop) { return stop != nullptr && stop->load(); }

// What one vehicle has done so far.
struct VehicleState {
  std::string id;
  uint64_t episode = 0;  // the episode being driven
  bool eval = false;     // ... an evaluation drive
  bool done = false;     // drove max_episodes
  double distance_m = 0.0, fuel_g = 0.0, time_s = 0.0;
  uint64_t reported_experience_steps = 0;
  int64_t steps = 0;
  int64_t episodes_finished = 0;
  policy::PolicyRng rng{0};
  prometheus::Counter* steps_total = nullptr;
  prometheus::Counter* experience_total = nullptr;
  prometheus::Counter* shifts_total = nullptr;
  prometheus::Gauge* version = nullptr;
  prometheus::Gauge* running_mpg = nullptr;
  prometheus::Gauge* accel_rmse = nullptr;
};

// One run of RunActor: the fleet, its metrics and experience writer, the policy acting now,
// and the per-step buffers. Run() is the stepping loop; each step is ApplyQueuedVersion,
// DropExpiredVersion, Decide (observations, the acting rule, the safety envelope), the plant
// step, Record (experience), FinishEpisodes and Pace.
class ActorLoop {
 public:
  ActorLoop(const ActorConfig& config, const std::atomic<bool>* stop,
            const std::function<void(const std::string&)>& print)
      : config_(config), stop_(stop), print_(print), run_start_(absl::Now()) {}

  absl::Status Run();

 private:
  bool stopped() const { return Stopped(stop_); }
  void Print(const std::string& line) { PrintLine(print_, line); }
  // Episode e of a vehicle is an evaluation drive (episode 0 a training drive unless every
  // episode is an evaluation drive).
  bool IsEval(uint64_t e) const {
    return config_.eval_every_episodes > 0 &&
           (e + 1) % static_cast<uint64_t>(config_.eval_every_episodes) == 0;
  }
  // The world, the fleet, the baselines, the metrics and the vehicles' state.
  absl::Status StartFleet();
  // The experience and telemetry writers, the trusted keys, the restored version, the watch.
  absl::Status StartDelivery();
  // The state_dir record, verified as a downloaded version is: driven from the first step
  // when good; `resume` says where the watch stands.
  void RestoreState(PolicyWatcher::Resume* resume);
  // Waits for a replay service (nobody would see experience written before one matched).
  void WaitForReplay();
  void SetVersion(uint64_t version);
  void ApplyQueuedVersion();
  void DropExpiredVersion();
  // Observations, decisions and the enveloped commands of every vehicle for this step.
  absl::Status Decide();
  absl::Status Record();
  absl::Status FinishEpisodes();
  void Pace();
  // Flushes the writer and waits for the replay service's acks; the closing lines.
  absl::Status Finish(absl::Status result);
  // Hands the current `record_` of vehicle i to the writer, waiting through back-pressure.
  absl::Status AddExperience(int i);
  // The transition of vehicle i's decision interval, to replay (training drives only).
  absl::Status Emit(int i);
  void SyncResendMetrics();
  const policy::ControllerConfig& controller() const {
    return agent_ ? agent_->controller : source_controller_;
  }

  const ActorConfig& config_;
  const std::atomic<bool>* const stop_;
  const std::function<void(const std::string&)>& print_;
  const absl::Time run_start_;
  int n_ = 0;
  policy::AgentKind kind_ = policy::AgentKind::kRpl;
  policy::ObservationMode observation_ = policy::ObservationMode::kEcoAssist;
  int num_gears_ = 0, os_ = 0;
  double fuel_density_ = 0.0;
  uint64_t actor_seed_ = 0;
  std::unique_ptr<fleet_sim::Fleet> fleet_;
  std::unique_ptr<MetricsServer> metrics_server_;
  std::unique_ptr<ActorMetrics> metrics_;
  std::vector<VehicleState> vehicles_;
  std::unique_ptr<ExperienceWriter> writer_;
  std::unique_ptr<TelemetryWriter> telemetry_;
  prometheus::Counter *clamps_residual_ = nullptr, *clamps_torque_ = nullptr,
                      *clamps_gear_ = nullptr, *clamps_driver_ = nullptr;
  prometheus::Gauge *peak_applied_ = nullptr, *peak_residual_ = nullptr;
  double peak_applied_nm_ = 0.0, peak_residual_nm_ = 0.0;
  std::shared_ptr<PolicyTrust> trust_;
  std::optional<FetchedPolicy> restored_;
  PolicyQueue queue_;
  std::unique_ptr<PolicyWatcher> watcher_;
  // The policy acting now (none: the source alone).
  std::optional<policy::AgentPolicy> agent_;
  uint64_t version_ = 0;
  int64_t version_create_time_unix_ms_ = 0;
  policy::ControllerConfig source_controller_;  // observation scaling before any policy
  bool first_step_ = true;
  std::vector<double> src_torque_, torque_;
  std::vector<int> src_gear_, gear_;
  std::vector<policy::VehicleObservation> vobs_;
  Eigen::MatrixXf obs_;
  fleet_sim::StepOutputs out_;
  ExperienceStepRecord record_;
  // Each vehicle's decision interval (the policy's controller.decision_steps; the source alone:
  // every step) and the transition it makes for replay: column i of `obs_` keeps the state of
  // vehicle i's decision, pending_[i] the rest of its record until the interval ends.
  std::vector<policy::HeldAction> held_;
  std::vector<ExperienceStepRecord> pending_;
  absl::Duration step_wall_;
  absl::Time next_tick_, rate_start_;
  int64_t rate_steps_ = 0;
  int64_t reported_resent_ = 0;
};

}  // namespace rpl::actor::internal

#endif  // RPL_ACTOR_ACTOR_LOOP_H_
