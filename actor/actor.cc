#include "actor/actor.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "actor/actor_loop.h"
#include "actor/policy_state.h"
#include "common/status_macros.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/world.h"

namespace rpl::actor {
namespace internal {
namespace {

// splitmix64 of a combination: the per-vehicle seeds.
uint64_t Mix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

}  // namespace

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

namespace {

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

}  // namespace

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
    restored_.reset();  // its weight bytes and message copy are not needed any more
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

}  // namespace internal

absl::Status RunActor(const ActorConfig& config, const std::atomic<bool>* stop,
                      const std::function<void(const std::string&)>& print) {
  internal::ActorLoop loop(config, stop, print);
  return loop.Run();
}

}  // namespace rpl::actor
