#include "actor/actor.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "actor/actor_metrics.h"
#include "actor/experience_writer.h"
#include "actor/policy_client.h"
#include "actor/policy_state.h"
#include "actor/policy_watcher.h"
#include "actor/telemetry_writer.h"
#include "common/metrics.h"
#include "common/status_macros.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/world.h"
#include "policy/acting.h"
#include "policy/agent_policy.h"
#include "policy/fleet_observation.h"
#include "policy/hybrid_policy.h"

namespace rpl::actor {
namespace {

// splitmix64 of a combination: the per-vehicle seeds.
uint64_t Mix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

uint64_t ActorSeed(uint64_t seed, const std::string& actor_id) {
  uint64_t h = 1469598103934665603ULL;  // FNV-1a of the id
  for (unsigned char ch : actor_id) h = (h ^ ch) * 1099511628211ULL;
  return Mix(seed ^ Mix(h));
}

// Seed of vehicle i's episode e (lead noise), and of its action sampling.
uint64_t EpisodeSeed(uint64_t actor_seed, int i, uint64_t e) {
  return Mix(actor_seed ^ Mix(static_cast<uint64_t>(i) * 0x100000001B3ULL + e));
}
uint64_t SamplingSeed(uint64_t actor_seed, int i) {
  return Mix(Mix(actor_seed + 0x5A17ULL) ^ static_cast<uint64_t>(i));
}

void PrintLine(const std::function<void(const std::string&)>& print, const std::string& line) {
  if (print) {
    print(line);
  } else {
    std::cout << line << std::endl;
  }
}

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

bool Stopped(const std::atomic<bool>* stop) { return stop != nullptr && stop->load(); }

// Each vehicle's baseline: the MPG of one drive of its route by the source policy alone, with
// the vehicle's own parameters and no lead-vehicle noise (what an evaluation drive on policy
// version 0 gives).
std::vector<double> BaselineMpg(std::shared_ptr<const fleet_sim::World> world,
                                std::vector<fleet_sim::VehicleSpec> specs) {
  for (fleet_sim::VehicleSpec& s : specs) s.noise = false;
  const int n = static_cast<int>(specs.size());
  fleet_sim::Fleet fleet(std::move(world), std::move(specs), /*auto_reset=*/false);
  std::vector<double> torque(n), mpg(n, 0.0);
  std::vector<int> gear(n);
  fleet_sim::StepOutputs out;
  while (!fleet.all_finished()) {
    fleet.SourceActions(torque.data(), gear.data());
    for (int i = 0; i < n; ++i) {
      if (fleet.finished(i)) {
        torque[i] = 0.0;
        gear[i] = 0;
      }
    }
    fleet.Step(torque.data(), gear.data(), &out);
    for (const auto& [i, m] : fleet.TakeFinished()) mpg[i] = m.mpg;
  }
  return mpg;
}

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

absl::Status ActorLoop::StartFleet() {
  using namespace fleet_sim;
  n_ = config_.vehicles;
  kind_ = config_.agent;
  // The state the vehicles report (Validate() checked sim.observation); every policy applied
  // has to read it (CheckFitsActor).
  const absl::StatusOr<policy::ObservationMode> parsed_observation =
      policy::ParseObservationMode(config_.sim.observation);
  if (!parsed_observation.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("sim.", parsed_observation.status().message()));
  }
  observation_ = *parsed_observation;

  // The world: one cycle per route; vehicle i drives routes[i % routes.size()].
  std::vector<DriveCycle> cycles;
  for (const std::string& r : config_.routes) {
    auto cycle = ResolveCycle(r, config_.sim.vehicle.max_road_speed_kmh / 3.6);
    if (!cycle.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("routes: '", r, "': ", cycle.status().message()));
    }
    cycles.push_back(*std::move(cycle));
  }
  auto world = World::Create(config_.sim, std::move(cycles));
  if (!world.ok()) return world.status();
  num_gears_ = (*world)->num_gears();
  fuel_density_ = config_.sim.engine.fuel_density_g_per_l;

  actor_seed_ = ActorSeed(config_.seed, config_.actor_id);
  std::vector<VehicleSpec> specs = MakeFleetSpecs(
      config_.sim, n_, static_cast<int>(config_.routes.size()), actor_seed_, config_.noise);
  for (int i = 0; i < n_; ++i) {
    specs[i].seed = EpisodeSeed(actor_seed_, i, 0);
    specs[i].noise = config_.noise && !IsEval(0);
  }
  const std::vector<double> baseline = BaselineMpg(*world, specs);
  fleet_ = std::make_unique<Fleet>(*world, specs, /*auto_reset=*/false);

  auto metrics_server = MetricsServer::Start(config_.metrics_address);
  if (!metrics_server.ok()) return metrics_server.status();
  metrics_server_ = *std::move(metrics_server);
  metrics_ = std::make_unique<ActorMetrics>(metrics_server_->registry());
  vehicles_.resize(n_);
  for (int i = 0; i < n_; ++i) {
    VehicleState& v = vehicles_[i];
    v.id = config_.vehicle_id(i);
    v.eval = IsEval(0);
    v.rng.set_state(SamplingSeed(actor_seed_, i));
    const prometheus::Labels l{{"vehicle", v.id}};
    v.steps_total = &metrics_->steps.Add(l);
    v.experience_total = &metrics_->experience_steps.Add(l);
    v.shifts_total = &metrics_->shifts.Add(l);
    v.version = &metrics_->policy_version.Add(l);
    v.running_mpg = &metrics_->running_mpg.Add(l);
    v.accel_rmse = &metrics_->accel_rmse.Add(l);
    metrics_->baseline_mpg.Add(l).Set(baseline[i]);
  }
  Print(absl::StrCat("metrics on ", metrics_server_->address()));
  for (int i = 0; i < n_; ++i) {
    Print(absl::StrFormat("baseline %s mpg %.5f", vehicles_[i].id, baseline[i]));
  }
  // Every reason is exported from the start (at 0), so that sums and rates have series.
  for (const char* r : {kRejectUnsigned, kRejectUnknownKey, kRejectBadSignature, kRejectSha256,
                        kRejectShape, kRejectNonFinite, kRejectMetadata, kRejectMalformed,
                        kRejectAgentKind, kRejectObservation, kRejectGearbox, kRejectOlderVersion,
                        kRejectVersionConflict, kRejectExpired, kRejectStoredState}) {
    metrics_->rejects.Add({{"reason", r}});
  }
  clamps_residual_ = &metrics_->clamps.Add({{"bound", "residual"}});
  clamps_torque_ = &metrics_->clamps.Add({{"bound", "torque"}});
  clamps_gear_ = &metrics_->clamps.Add({{"bound", "gear"}});
  clamps_driver_ = &metrics_->clamps.Add({{"bound", "driver"}});
  peak_applied_ = &metrics_->peak_torque.Add({{"what", "applied"}});
  peak_residual_ = &metrics_->peak_torque.Add({{"what", "residual"}});
  return absl::OkStatus();
}

absl::Status ActorLoop::StartDelivery() {
  ExperienceWriterOptions wo;
  // A write blocked by back-pressure returns after a second, so that a stop is seen soon.
  wo.max_blocking = absl::Seconds(1);
  wo.domain_id = config_.domain_id;
  wo.topic = config_.topic;
  wo.chunk_steps = config_.chunk_steps;
  wo.resend_buffer_steps = config_.resend_buffer_steps;
  wo.resend_stall = absl::Seconds(config_.resend_stall_s);
  auto writer = ExperienceWriter::Create(wo);
  if (!writer.ok()) return writer.status();
  writer_ = *std::move(writer);
  auto telemetry = TelemetryWriter::Create(config_.domain_id, config_.telemetry_topic);
  if (!telemetry.ok()) return telemetry.status();
  telemetry_ = *std::move(telemetry);

  trust_ = std::make_shared<PolicyTrust>();
  auto keys = TrustedKeys::Load(config_.policy_public_keys);
  if (!keys.ok()) {
    return absl::Status(keys.status().code(),
                        absl::StrCat("policy_public_keys: ", keys.status().message()));
  }
  trust_->keys = *std::move(keys);
  trust_->require_signed = config_.requires_signed();
  PolicyWatcher::Resume resume;
  if (!config_.state_dir.empty()) RestoreState(&resume);
  metrics_->restored_version.Set(restored_ ? static_cast<double>(restored_->version) : 0.0);
  if (!config_.policy_address.empty()) {
    watcher_ = std::make_unique<PolicyWatcher>(config_, observation_, num_gears_, &queue_,
                                               &metrics_->rejects, trust_, resume);
    if (absl::Status s = watcher_->Start(); !s.ok()) return s;
  }
  return absl::OkStatus();
}

void ActorLoop::RestoreState(PolicyWatcher::Resume* resume) {
  const std::string file = PolicyStatePath(config_.state_dir);
  StoredPolicyState stored = LoadPolicyState(config_.state_dir);
  absl::Status problem = stored.problem;
  std::string reason = kRejectStoredState;
  if (stored.found && problem.ok()) {
    absl::StatusOr<FetchedPolicy> p = VerifyPolicyVersion(*stored.message, trust_.get());
    if (p.ok()) problem = CheckFitsActor(*p, config_.agent, observation_, num_gears_);
    if (p.ok() && problem.ok()) problem = CheckAge(*p, config_.safety.max_policy_age_s);
    if (!p.ok()) problem = p.status();
    if (problem.ok()) {
      restored_ = *std::move(p);
    } else {
      reason = RejectReasonOf(problem);
      problem = absl::Status(problem.code(), absl::StrCat(file, ": ", problem.message()));
    }
  }
  if (!problem.ok()) {
    metrics_->rejects.Add({{"reason", reason}}).Increment();
    const std::string floor = stored.header_ok
                                  ? absl::StrCat(" newer than (or equal to) ", stored.version,
                                                 ", the version recorded as applied")
                                  : " (the recorded version number is unreadable)";
    std::fprintf(stderr,
                 "rpl-actor: %s: rejected stored policy state (reason %s): %s; driving the "
                 "source policy until the learner sends a version%s\n",
                 config_.actor_id.c_str(), reason.c_str(), std::string(problem.message()).c_str(),
                 floor.c_str());
  }
  if (stored.header_ok) {
    *resume = {stored.version, stored.weights_sha256, restored_.has_value()};
  }
}

void ActorLoop::WaitForReplay() {
  if (!writer_->WaitForReader(absl::Seconds(1))) {
    std::fprintf(stderr, "rpl-actor: %s: waiting for a replay service on DDS domain %d topic %s\n",
                 config_.actor_id.c_str(), config_.domain_id, config_.topic.c_str());
    while (!stopped() && !writer_->WaitForReader(absl::Milliseconds(100))) {
    }
  }
  // The replay service's acks of this actor's vehicles (a restarted actor continues their step
  // numbers after what the service holds).
  if (config_.resend_buffer_steps > 0 && !stopped()) {
    writer_->WaitForAckWriter(absl::Seconds(2));
  }
}

void ActorLoop::SetVersion(uint64_t version) {
  version_ = version;
  metrics_->actor_version.Set(static_cast<double>(version));
  for (VehicleState& v : vehicles_) v.version->Set(static_cast<double>(version));
}

void ActorLoop::ApplyQueuedVersion() {
  // One per step: every version acts at least one step.
  std::optional<FetchedPolicy> p = queue_.Pop();
  if (!p) return;
  version_create_time_unix_ms_ = p->create_time_unix_ms;
  agent_ = std::move(p->policy);
  metrics_->fallback.Set(0);
  metrics_->versions_applied.Increment();
  SetVersion(p->version);
  std::fprintf(stderr, "rpl-actor: %s: policy version %llu (%s, residual %s)\n",
               config_.actor_id.c_str(), static_cast<unsigned long long>(version_),
               agent_->actor.ArchitectureString().c_str(), agent_->residual_active ? "on" : "off");
  Print(absl::StrCat("applied policy version ", version_));
  // Recorded once applied (not when queued), for a restart to resume from.
  if (!config_.state_dir.empty() && p->received != nullptr) {
    if (absl::Status s = SavePolicyState(config_.state_dir, *p->received); !s.ok()) {
      metrics_->state_write_errors.Increment();
      std::fprintf(stderr, "rpl-actor: %s: cannot record policy version %llu: %s\n",
                   config_.actor_id.c_str(), static_cast<unsigned long long>(version_),
                   std::string(s.message()).c_str());
    }
  }
}

void ActorLoop::DropExpiredVersion() {
  // A policy that outlived its age limit gives way to the source policy.
  if (!agent_ || config_.safety.max_policy_age_s <= 0 ||
      absl::ToUnixMillis(absl::Now()) - version_create_time_unix_ms_ <=
          config_.safety.max_policy_age_s * 1000.0) {
    return;
  }
  std::fprintf(stderr,
               "rpl-actor: %s: policy version %llu is older than safety.max_policy_age_s %g "
               "s: driving the source policy alone\n",
               config_.actor_id.c_str(), static_cast<unsigned long long>(version_),
               config_.safety.max_policy_age_s);
  const uint64_t expired_version = version_;
  agent_.reset();
  metrics_->fallback.Set(1);
  metrics_->fallbacks.Increment();
  SetVersion(0);
  // After the metrics, so that a reader of this line sees them.
  Print(absl::StrCat("fallback to the source policy (version ", expired_version, " expired)"));
}

void ActorLoop::SyncResendMetrics() {
  const int64_t resent = writer_->resent_steps();
  if (resent > reported_resent_) {
    metrics_->resent_steps->Increment(static_cast<double>(resent - reported_resent_));
    reported_resent_ = resent;
  }
  metrics_->resend_buffer->Set(static_cast<double>(writer_->unacked_steps()));
}

absl::Status ActorLoop::AddExperience(int i) {
  VehicleState& v = vehicles_[i];
  absl::Status s = writer_->Add(v.id, v.episode, version_, record_);
  // Back-pressure: the replay service is behind (its rate limiter waits for the learner).
  // The vehicles wait with it until the pending chunks are written, or until stopped.
  while (absl::IsDeadlineExceeded(s) && !stopped()) {
    metrics_->backpressure_waits->Increment();
    s = writer_->WritePending();
  }
  if (!s.ok() && !absl::IsDeadlineExceeded(s)) return s;
  SyncResendMetrics();
  const uint64_t published = writer_->next_step(v.id);
  v.experience_total->Increment(static_cast<double>(published - v.reported_experience_steps));
  v.reported_experience_steps = published;
  return absl::OkStatus();
}

absl::Status ActorLoop::Emit(int i) {
  const policy::HeldAction& h = held_[i];
  record_ = pending_[i];  // pending records carry no observation: column i has it
  record_.observation.assign(obs_.col(i).data(), obs_.col(i).data() + os_);
  record_.reward = static_cast<float>(h.reward());
  for (float& t : record_.reward_terms) t /= static_cast<float>(h.steps());
  record_.plant_steps = h.steps();
  record_.done = false;
  held_[i].Take();
  return AddExperience(i);
}

absl::Status ActorLoop::Decide() {
  fleet_sim::Fleet& fleet = *fleet_;
  fleet.SourceActions(src_torque_.data(), src_gear_.data());
  bool any_due = false;
  for (int i = 0; i < n_; ++i) {
    vobs_[i] = policy::ObserveVehicle(fleet, i, src_torque_[i], src_gear_[i]);
    // The source alone decides every step: an interval of a policy that gave way ends here.
    if (!agent_ && !held_[i].due()) {
      held_[i].Cut();
      if (held_[i].pending() && !vehicles_[i].eval) RETURN_IF_ERROR(Emit(i));
      held_[i].Take();
    }
    if (!held_[i].due()) continue;
    policy::BuildObservation(kind_, observation_, controller(), vobs_[i], obs_.col(i).data());
    any_due = true;
  }
  std::optional<policy::HybridDistribution> d;
  if (agent_ && any_due) d = policy::ActionDistributions(*agent_, obs_);  // every vehicle at once
  const policy::ActingRule rule = agent_ ? policy::ActingRule::Of(*agent_) : policy::ActingRule{};
  for (int i = 0; i < n_; ++i) {
    VehicleState& v = vehicles_[i];
    if (fleet.finished(i)) {
      torque_[i] = 0.0;
      gear_[i] = 0;
      continue;
    }
    const bool decides = held_[i].due();
    if (decides && !agent_) {
      // The source alone, deterministic, every step.
      policy::ActStep s;
      if (kind_ == policy::AgentKind::kRpl) {
        s.action = policy::SourceOnlyAction(config_.gear_residual, src_gear_[i]);
      } else {
        s.action = {std::clamp(src_torque_[i] / controller().rl_torque_scale_nm, -1.0, 1.0),
                    src_gear_[i] + 1};
      }
      s.command = {src_torque_[i], src_gear_[i]};
      held_[i].Start(s, vobs_[i], 1);
    } else if (decides) {
      // The acting rule rpl train and rpl eval use (policy/acting.h), held for the policy's
      // decision interval.
      held_[i].Start(policy::Act(rule, *d, i, vobs_[i], !v.eval, v.rng), vobs_[i],
                     agent_->controller.decision_steps);
    }
    policy::TruckCommand cmd = held_[i].Command(rule, vobs_[i]);
    if (decides) {
      ExperienceStepRecord& p = pending_[i];
      p.source_torque_nm = static_cast<float>(src_torque_[i]);
      p.source_gear_change = src_gear_[i];
      p.action_torque = static_cast<float>(held_[i].decision().action.torque);
      p.action_gear = held_[i].decision().action.gear;
      p.log_prob = static_cast<float>(held_[i].decision().log_prob);
      p.reward_terms = {};
    }
    // The envelope, on every command (source-only ones too): nothing reaches the truck
    // outside it.
    EnvelopeClamps hit;
    const DriverContext driver{fleet.desired_accel_mps2(i), fleet.gap_m(i),
                               fleet.closing_speed_mps(i)};
    cmd = ApplySafetyEnvelope(config_.safety, kind_, src_torque_[i], fleet.gear(i), num_gears_, cmd,
                              &hit, &driver);
    if (hit.driver) clamps_driver_->Increment();
    if (hit.residual) clamps_residual_->Increment();
    if (hit.torque) clamps_torque_->Increment();
    if (hit.gear) clamps_gear_->Increment();
    if (std::abs(cmd.torque_nm) > peak_applied_nm_) {
      peak_applied_nm_ = std::abs(cmd.torque_nm);
      peak_applied_->Set(peak_applied_nm_);
    }
    if (std::abs(hit.residual_nm) > peak_residual_nm_) {
      peak_residual_nm_ = std::abs(hit.residual_nm);
      peak_residual_->Set(peak_residual_nm_);
    }
    torque_[i] = cmd.torque_nm;
    gear_[i] = cmd.gear_change;
  }
  return absl::OkStatus();
}

absl::Status ActorLoop::Record() {
  for (int i = 0; i < n_; ++i) {
    VehicleState& v = vehicles_[i];
    if (v.done) continue;
    ++v.steps;
    ++rate_steps_;
    v.steps_total->Increment();
    ExperienceStepRecord& p = pending_[i];
    if (held_[i].steps() == 0) {  // the interval's first step: what the truck applied
      p.applied_torque_nm = static_cast<float>(out_.applied_torque_nm[i]);
      p.applied_gear_change = out_.applied_gear_change[i];
    }
    for (int k = 0; k < fleet_sim::kNumRewardTerms; ++k) {
      p.reward_terms[k] += static_cast<float>(std::clamp(out_.terms[k][i], 0.0, 1.0));
    }
    held_[i].Record(out_.reward[i], 1.0);     // the replay service discounts (plant_steps)
    if (fleet_->finished(i)) held_[i].Cut();  // the episode ended: so does the interval
    if (!held_[i].due()) continue;
    if (v.eval) {
      held_[i].Take();
      continue;
    }
    RETURN_IF_ERROR(Emit(i));
  }
  return absl::OkStatus();
}

absl::Status ActorLoop::FinishEpisodes() {
  fleet_sim::Fleet& fleet = *fleet_;
  std::vector<std::pair<int, fleet_sim::EpisodeMetrics>> finished = fleet.TakeFinished();
  // The final states, for bootstrapping (their action fields carry nothing).
  if (!finished.empty()) fleet.SourceActions(src_torque_.data(), src_gear_.data());
  for (const auto& [i, m] : finished) {
    VehicleState& v = vehicles_[i];
    if (!v.eval) {
      const policy::VehicleObservation last =
          policy::ObserveVehicle(fleet, i, src_torque_[i], src_gear_[i]);
      policy::BuildObservation(kind_, observation_, controller(), last, record_.observation.data());
      record_.source_torque_nm = static_cast<float>(src_torque_[i]);
      record_.source_gear_change = src_gear_[i];
      record_.applied_torque_nm = 0.0f;
      record_.applied_gear_change = 0;
      record_.action_torque = 0.0f;
      record_.action_gear = 1;
      record_.log_prob = 0.0f;
      record_.reward = 0.0f;
      record_.reward_terms = {};
      record_.plant_steps = 1;
      record_.done = true;
      RETURN_IF_ERROR(AddExperience(i));
    }
    const char* k = v.eval ? "eval" : "train";
    v.distance_m += m.distance_m;
    v.fuel_g += m.fuel_g;
    v.time_s += m.travel_time_s;
    ++v.episodes_finished;
    const double running = fleet_sim::MilesPerGallon(v.distance_m, v.fuel_g, fuel_density_);
    metrics_->cycle_mpg.Add({{"vehicle", v.id}, {"kind", k}}).Set(m.mpg);
    metrics_->episodes.Add({{"vehicle", v.id}, {"kind", k}}).Increment();
    v.running_mpg->Set(running);
    v.accel_rmse->Set(m.accel_rmse_mps2);
    v.shifts_total->Increment(m.shifts);
    Print(
        absl::StrFormat("episode %s %d %s mpg %.5f accel_rmse_mps2 %.4f shifts %d "
                        "policy_version %d",
                        v.id, v.episode, k, m.mpg, m.accel_rmse_mps2, m.shifts, version_));
    VehicleTelemetryRecord t;
    t.vehicle_id = v.id;
    t.policy_version = version_;
    t.last_cycle_mpg = m.mpg;
    t.running_mpg = running;
    t.accel_rmse_mps2 = m.accel_rmse_mps2;
    t.shifts = static_cast<uint32_t>(m.shifts);
    t.time_s = v.time_s;
    if (absl::Status s = telemetry_->Write(t); !s.ok()) {
      std::fprintf(stderr, "rpl-actor: %s: telemetry: %s\n", v.id.c_str(),
                   std::string(s.message()).c_str());
    }
    // The next episode, or none.
    ++v.episode;
    if (config_.max_episodes > 0 && v.episode >= static_cast<uint64_t>(config_.max_episodes)) {
      v.done = true;  // stays finished in the fleet
      continue;
    }
    v.eval = IsEval(v.episode);
    fleet.set_noise(i, config_.noise && !v.eval);
    fleet.Reset(i, EpisodeSeed(actor_seed_, i, v.episode));
  }
  return absl::OkStatus();
}

void ActorLoop::Pace() {
  const absl::Time now = absl::Now();
  if (now - rate_start_ >= absl::Seconds(1)) {
    metrics_->steps_per_second.Set(rate_steps_ / absl::ToDoubleSeconds(now - rate_start_));
    rate_start_ = now;
    rate_steps_ = 0;
  }
  if (step_wall_ > absl::ZeroDuration()) {
    next_tick_ += step_wall_;
    if (next_tick_ > now) {
      absl::SleepFor(next_tick_ - now);
    } else if (now - next_tick_ > absl::Seconds(1)) {
      next_tick_ = now;  // far behind: do not race to catch up
    }
  }
}

absl::Status ActorLoop::Finish(absl::Status result) {
  if (watcher_) watcher_->Stop();
  if (absl::Status s = writer_->Flush(); !s.ok() && result.ok()) result = s;
  for (VehicleState& v : vehicles_) {
    const uint64_t published = writer_->next_step(v.id);
    if (published > v.reported_experience_steps) {
      v.experience_total->Increment(static_cast<double>(published - v.reported_experience_steps));
      v.reported_experience_steps = published;
    }
  }
  if (result.ok()) {
    if (absl::Status s = writer_->WaitForAcks(absl::Seconds(5)); !s.ok()) {
      std::fprintf(stderr, "rpl-actor: %s: experience not acknowledged: %s\n",
                   config_.actor_id.c_str(), std::string(s.message()).c_str());
    }
    // The replay service's acks: everything durable there (resending after a restart of it).
    const absl::Time deadline = absl::Now() + absl::Seconds(config_.final_ack_timeout_s);
    absl::Status durable = writer_->WaitForDurable(absl::ZeroDuration());
    while (absl::IsDeadlineExceeded(durable) && !stopped() && absl::Now() < deadline) {
      durable = writer_->WaitForDurable(absl::Milliseconds(100));
      SyncResendMetrics();
    }
    SyncResendMetrics();
    if (!durable.ok()) {
      std::fprintf(stderr, "rpl-actor: %s: experience not acknowledged durable: %s\n",
                   config_.actor_id.c_str(), std::string(durable.message()).c_str());
    }
  }
  Print(absl::StrCat("experience resent_steps ", writer_->resent_steps(), " dropped_steps ",
                     writer_->dropped_steps(), " unacked_steps ", writer_->unacked_steps()));
  for (const VehicleState& v : vehicles_) {
    Print(absl::StrCat("final ", v.id, " steps ", v.steps, " experience_steps ",
                       v.reported_experience_steps, " episodes ", v.episodes_finished));
  }
  return result;
}

absl::Status ActorLoop::Run() {
  RETURN_IF_ERROR(config_.Validate());
  if (!config_.state_dir.empty()) RETURN_IF_ERROR(PrepareStateDir(config_.state_dir));
  RETURN_IF_ERROR(StartFleet());
  RETURN_IF_ERROR(StartDelivery());
  WaitForReplay();

  source_controller_.num_gears = num_gears_;
  if (restored_) {
    version_create_time_unix_ms_ = restored_->create_time_unix_ms;
    agent_ = std::move(restored_->policy);
    SetVersion(restored_->version);
    std::fprintf(stderr, "rpl-actor: %s: policy version %llu restored from %s (%s, residual %s)\n",
                 config_.actor_id.c_str(), static_cast<unsigned long long>(version_),
                 PolicyStatePath(config_.state_dir).c_str(),
                 agent_->actor.ArchitectureString().c_str(),
                 agent_->residual_active ? "on" : "off");
    Print(absl::StrCat("restored policy version ", version_, " from ",
                       PolicyStatePath(config_.state_dir)));
  }
  os_ = policy::ObservationSize(kind_, observation_);
  src_torque_.assign(n_, 0.0);
  torque_.assign(n_, 0.0);
  src_gear_.assign(n_, 0);
  gear_.assign(n_, 0);
  vobs_.resize(n_);
  obs_.resize(os_, n_);
  record_.observation.resize(os_);
  held_.resize(n_);
  pending_.resize(n_);
  step_wall_ = config_.realtime_factor > 0
                   ? absl::Seconds(config_.sim.dt_s / config_.realtime_factor)
                   : absl::ZeroDuration();
  next_tick_ = rate_start_ = absl::Now();

  absl::Status result;
  while (result.ok() && !stopped() && !fleet_->all_finished()) {
    ApplyQueuedVersion();
    DropExpiredVersion();
    result = Decide();
    if (!result.ok()) break;
    if (first_step_) {
      first_step_ = false;
      Print(absl::StrCat("first step policy_version ", version_, " after_ms ",
                         absl::ToInt64Milliseconds(absl::Now() - run_start_)));
    }
    fleet_->Step(torque_.data(), gear_.data(), &out_);
    result = Record();
    if (result.ok()) result = FinishEpisodes();
    if (result.ok()) Pace();
  }
  return Finish(result);
}

}  // namespace

absl::Status RunActor(const ActorConfig& config, const std::atomic<bool>* stop,
                      const std::function<void(const std::string&)>& print) {
  ActorLoop loop(config, stop, print);
  return loop.Run();
}

}  // namespace rpl::actor
