#include "actor/policy_watcher.h"

#include <algorithm>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"

namespace rpl::actor {

// The checks of a verified version that depend on this actor: its agent kind, the state it
// reads (sim.observation) and its gearbox. The error carries the reason label and starts with
// "policy version N".
absl::Status CheckFitsActor(const FetchedPolicy& p, policy::AgentKind agent,
                            policy::ObservationMode observation, int num_gears) {
  const std::string where = absl::StrCat("policy version ", p.version);
  if (p.policy.kind != agent) {
    return WithRejectReason(absl::FailedPreconditionError(absl::StrCat(
                                where, ": a ", policy::AgentKindName(p.policy.kind),
                                " policy, this actor runs ", policy::AgentKindName(agent))),
                            kRejectAgentKind);
  }
  if (absl::Status s = policy::CheckPolicyObservation(p.policy, observation); !s.ok()) {
    return WithRejectReason(absl::FailedPreconditionError(absl::StrCat(where, ": ", s.message())),
                            kRejectObservation);
  }
  if (p.policy.controller.num_gears != num_gears) {
    return WithRejectReason(absl::FailedPreconditionError(
                                absl::StrCat(where, ": trained for ", p.policy.controller.num_gears,
                                             " gears, these trucks have ", num_gears)),
                            kRejectGearbox);
  }
  return absl::OkStatus();
}

// safety.max_policy_age_s: the error (reason expired) when the version is older than that.
absl::Status CheckAge(const FetchedPolicy& p, double max_policy_age_s) {
  if (max_policy_age_s <= 0) return absl::OkStatus();
  const double age_s = (absl::ToUnixMillis(absl::Now()) - p.create_time_unix_ms) / 1000.0;
  if (age_s <= max_policy_age_s) return absl::OkStatus();
  return WithRejectReason(
      absl::FailedPreconditionError(
          absl::StrCat("policy version ", p.version, ": created ", absl::StrFormat("%.1f", age_s),
                       " s ago, more than safety.max_policy_age_s ", max_policy_age_s)),
      kRejectExpired);
}

PolicyWatcher::PolicyWatcher(const ActorConfig& config, policy::ObservationMode observation,
                             int num_gears, PolicyQueue* queue,
                             prometheus::Family<prometheus::Counter>* rejects,
                             std::shared_ptr<const PolicyTrust> trust, const Resume& resume)
    : config_(config),
      observation_(observation),
      num_gears_(num_gears),
      queue_(queue),
      rejects_(rejects),
      trust_(std::move(trust)),
      last_queued_(resume.version),
      last_queued_sha256_(resume.weights_sha256),
      want_same_(resume.version != 0 && !resume.driving) {}

absl::Status PolicyWatcher::Start() {
  auto client = PolicyClient::Create({.server_address = config_.policy_address,
                                      .vehicle_id = config_.actor_id,
                                      .trust = trust_,
                                      .tls = config_.tls,
                                      .watch_wait_for_ready = true});
  if (!client.ok()) return client.status();
  client_ = *std::move(client);
  thread_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void PolicyWatcher::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (client_) client_->Cancel();
  if (thread_.joinable()) thread_.join();
}

bool PolicyWatcher::stopping() {
  std::lock_guard<std::mutex> lock(mu_);
  return stopping_;
}

void PolicyWatcher::Reject(const std::string& reason, const std::string& why) {
  // A reconnect streams the newest version again: count each distinct rejection once.
  if (!rejected_.insert(reason + "|" + why).second) return;
  rejects_->Add({{"reason", reason}}).Increment();
  std::fprintf(stderr, "rpl-actor: %s: rejected policy (reason %s): %s\n", config_.actor_id.c_str(),
               reason.c_str(), why.c_str());
}

bool PolicyWatcher::OnPolicy(absl::StatusOr<FetchedPolicy> p) {
  if (stopping()) return false;
  backoff_ = absl::Milliseconds(100);
  if (!p.ok()) {
    Reject(RejectReasonOf(p.status()), std::string(p.status().message()));
    return true;
  }
  after_ = std::max(after_, p->version);
  const std::string where = absl::StrCat("policy version ", p->version);
  if (absl::Status s = CheckFitsActor(*p, config_.agent, observation_, num_gears_); !s.ok()) {
    Reject(RejectReasonOf(s), std::string(s.message()));
    return true;
  }
  // Versions only go up. The same number again is a reconnect when its bytes are the same
  // (or, after a restart whose record could not be driven, that very version: taken).
  if (p->version == last_queued_) {
    if (p->weights_sha256 != last_queued_sha256_) {
      Reject(kRejectVersionConflict,
             absl::StrCat(where, ": already applied with sha256 ", last_queued_sha256_,
                          ", now offered with ", p->weights_sha256));
      return true;
    }
    if (!want_same_) return true;
  }
  if (p->version < last_queued_) {
    Reject(kRejectOlderVersion,
           absl::StrCat(where, " is older than version ", last_queued_,
                        " already accepted (a rollback is published as a newer version)"));
    return true;
  }
  if (absl::Status s = CheckAge(*p, config_.safety.max_policy_age_s); !s.ok()) {
    Reject(RejectReasonOf(s), std::string(s.message()));
    return true;
  }
  last_queued_ = p->version;
  last_queued_sha256_ = p->weights_sha256;
  want_same_ = false;
  if (p->rollback) {
    std::fprintf(stderr,
                 "rpl-actor: %s: policy version %llu is a signed rollback to the weights of "
                 "version %llu\n",
                 config_.actor_id.c_str(), static_cast<unsigned long long>(p->version),
                 static_cast<unsigned long long>(p->rollback_to_version));
  }
  queue_->Push(*std::move(p));
  return true;
}

void PolicyWatcher::Run() {
  std::string last_error;
  while (!stopping()) {
    absl::Status s = client_->Watch(
        after_, [this](absl::StatusOr<FetchedPolicy> p) { return OnPolicy(std::move(p)); });
    if (stopping()) break;
    const std::string error = s.ok() ? "stream ended" : std::string(s.message());
    if (error != last_error) {
      std::fprintf(stderr, "rpl-actor: policy watch on %s: %s; retrying\n",
                   config_.policy_address.c_str(), error.c_str());
      last_error = error;
    }
    std::unique_lock<std::mutex> lock(mu_);
    wake_.wait_for(lock, absl::ToChronoMilliseconds(backoff_), [this] { return stopping_; });
    backoff_ = std::min(backoff_ * 2, absl::Seconds(5));
  }
}

}  // namespace rpl::actor
