#include "actor/actor_loop.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "actor/policy_state.h"
#include "actor/safety_envelope.h"
#include "common/status_macros.h"

namespace rpl::actor::internal {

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

}  // namespace rpl::actor::internal
