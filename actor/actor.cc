#include "actor/actor.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "actor/experience_writer.h"
#include "actor/policy_client.h"
#include "actor/policy_state.h"
#include "actor/telemetry_writer.h"
#include "common/metrics.h"
#include "common/yaml_config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/world.h"
#include "policy/acting.h"
#include "policy/agent_policy.h"
#include "policy/fleet_observation.h"
#include "policy/hybrid_policy.h"

namespace rpl::actor {
namespace {

// A field that fails validation: its section ("" = top level), its key and what is wrong.
struct Problem {
  const char* section;
  const char* key;
  std::string what;
};

std::optional<Problem> FirstProblem(const ActorConfig& c) {
  if (c.actor_id.empty() || c.actor_id.size() > 58) {
    return Problem{"", "actor_id", absl::StrCat("'", c.actor_id, "' has to be 1..58 bytes")};
  }
  for (char ch : c.actor_id) {
    const bool ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') ||
                    (ch >= '0' && ch <= '9') || ch == '_' || ch == '.' || ch == '-';
    if (!ok) {
      return Problem{"", "actor_id",
                     absl::StrCat("'", c.actor_id, "' may hold only letters, digits, _ . -")};
    }
  }
  if (c.vehicles < 1 || c.vehicles > 1024) {
    return Problem{"", "vehicles", absl::StrCat(c.vehicles, " has to be in 1..1024")};
  }
  if (!c.policy_address.empty() && c.policy_address.rfind(':') == std::string::npos) {
    return Problem{"", "policy_address",
                   absl::StrCat("'", c.policy_address, "' is not host:port (or empty)")};
  }
  for (const std::string& k : c.policy_public_keys) {
    if (k.empty()) return Problem{"", "policy_public_keys", "holds an empty path"};
  }
  if (c.require_signed.value_or(false) && c.policy_public_keys.empty()) {
    return Problem{"", "require_signed",
                   "is true but policy_public_keys is empty (no key to check signatures with)"};
  }
  if (absl::Status s = c.safety.Validate(); !s.ok()) {
    // "safety.FIELD (...) ...": the section and the key.
    const std::string msg(s.message());
    static const std::string kFields[] = {
        "max_residual_torque_nm",      "min_torque_nm",     "max_torque_nm", "max_policy_age_s",
        "driver_brake_threshold_mps2", "driver_ttc_limit_s"};
    for (const std::string& f : kFields) {
      if (msg.rfind("safety." + f + " ", 0) == 0) {
        return Problem{"safety", f.c_str(), msg.substr(7 + f.size() + 1)};
      }
    }
    return Problem{"", "safety", msg};
  }
  if (c.state_dir.find('\0') != std::string::npos) {
    return Problem{"", "state_dir", "holds a NUL byte"};
  }
  if (c.metrics_address.rfind(':') == std::string::npos) {
    return Problem{"", "metrics_address",
                   absl::StrCat("'", c.metrics_address, "' is not host:port")};
  }
  if (c.domain_id < 0 || c.domain_id > 230) {
    return Problem{"dds", "domain_id", absl::StrCat(c.domain_id, " is outside 0..230")};
  }
  if (c.topic.empty()) return Problem{"dds", "topic", "is empty"};
  if (c.telemetry_topic.empty()) return Problem{"dds", "telemetry_topic", "is empty"};
  if (c.telemetry_topic == c.topic) {
    return Problem{"dds", "telemetry_topic", absl::StrCat("'", c.topic, "' is also dds.topic")};
  }
  if (c.chunk_steps < 1 || c.chunk_steps > 4096) {
    return Problem{"", "chunk_steps", absl::StrCat(c.chunk_steps, " has to be in 1..4096")};
  }
  if (c.resend_buffer_steps < 0 || (c.resend_buffer_steps > 0 && c.resend_buffer_steps < c.chunk_steps)) {
    return Problem{"", "resend_buffer_steps",
                   absl::StrCat(c.resend_buffer_steps, " has to be 0 or >= chunk_steps (",
                                c.chunk_steps, ")")};
  }
  if (!(c.resend_stall_s > 0.0) || !std::isfinite(c.resend_stall_s)) {
    return Problem{"", "resend_stall_s", absl::StrCat(c.resend_stall_s, " has to be > 0")};
  }
  if (!(c.final_ack_timeout_s >= 0.0) || !std::isfinite(c.final_ack_timeout_s)) {
    return Problem{"", "final_ack_timeout_s",
                   absl::StrCat(c.final_ack_timeout_s, " has to be >= 0")};
  }
  if (c.routes.empty()) return Problem{"", "routes", "has to name at least one route"};
  for (const std::string& r : c.routes) {
    if (r.empty()) return Problem{"", "routes", "holds an empty route"};
  }
  if (c.eval_every_episodes < 0) {
    return Problem{"", "eval_every_episodes",
                   absl::StrCat(c.eval_every_episodes, " has to be >= 0 (0: never)")};
  }
  if (c.max_episodes < 0) {
    return Problem{"", "max_episodes",
                   absl::StrCat(c.max_episodes, " has to be >= 0 (0: no limit)")};
  }
  if (!(c.realtime_factor >= 0.0) || !std::isfinite(c.realtime_factor)) {
    return Problem{"", "realtime_factor",
                   absl::StrCat(c.realtime_factor, " has to be >= 0 (0: as fast as possible)")};
  }
  if (absl::Status s = c.sim.Validate(); !s.ok()) {
    return Problem{"", "sim", std::string(s.message())};
  }
  return std::nullopt;
}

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

// The metrics of the actor and of each vehicle.
struct ActorMetrics {
  explicit ActorMetrics(prometheus::Registry& r)
      : cycle_mpg(GaugeFamily(r, "rpl_vehicle_cycle_mpg",
                              "MPG (miles per US gallon) of the vehicle's last completed cycle")),
        running_mpg(GaugeFamily(r, "rpl_vehicle_running_mpg",
                                "Miles per US gallon over everything the vehicle drove")),
        baseline_mpg(GaugeFamily(r, "rpl_vehicle_baseline_mpg",
                                 "MPG of the source policy alone on the vehicle's route (the "
                                 "vehicle's own parameters, no lead noise), computed at start-up")),
        accel_rmse(GaugeFamily(r, "rpl_vehicle_accel_rmse_mps2",
                               "RMS acceleration error of the last completed cycle, m/s^2")),
        shifts(CounterFamily(r, "rpl_vehicle_shifts_total", "Gear shifts of the vehicle")),
        policy_version(GaugeFamily(r, "rpl_vehicle_policy_version",
                                   "Policy version acting on the vehicle (0: the source alone)")),
        steps(CounterFamily(r, "rpl_vehicle_steps_total", "Control steps the vehicle drove")),
        episodes(CounterFamily(r, "rpl_vehicle_episodes_total",
                               "Episodes the vehicle finished, by kind (train, eval)")),
        experience_steps(CounterFamily(r, "rpl_vehicle_experience_steps_total",
                                       "Steps handed to the experience writer (the vehicle's "
                                       "published step count)")),
        versions_applied(
            CounterFamily(r, "rpl_actor_policy_versions_applied_total", "Policy versions applied")
                .Add({})),
        rejects(CounterFamily(r, "rpl_actor_policy_rejects_total",
                              "Policy versions rejected, by reason (signature, digest, shape, "
                              "finiteness, agent kind, observation, gearbox, version order, age)")),
        clamps(CounterFamily(r, "rpl_actor_safety_clamps_total",
                             "Vehicle commands the safety envelope changed, by bound (residual, "
                             "torque, gear, driver: the driver's braking floor)")),
        peak_torque(GaugeFamily(r, "rpl_actor_peak_torque_nm",
                                "Largest |wheel torque| since start, N*m, by what: applied (the "
                                "command after the safety envelope), residual (what the policy "
                                "added to the source, after safety.max_residual_torque_nm)")),
        fallback(GaugeFamily(r, "rpl_actor_policy_fallback",
                             "1 while the vehicles drive the source policy because the policy "
                             "outlived safety.max_policy_age_s")
                     .Add({})),
        fallbacks(CounterFamily(r, "rpl_actor_policy_fallbacks_total",
                                "Times the vehicles fell back to the source policy (policy "
                                "older than safety.max_policy_age_s)")
                      .Add({})),
        actor_version(
            GaugeFamily(r, "rpl_actor_policy_version", "Policy version applied last (0: none)")
                .Add({})),
        restored_version(GaugeFamily(r, "rpl_actor_policy_restored_version",
                                     "Policy version restored from state_dir at start and driven "
                                     "from the first step (0: none)")
                             .Add({})),
        state_write_errors(CounterFamily(r, "rpl_actor_policy_state_write_errors_total",
                                         "Applied policy versions that could not be recorded "
                                         "in state_dir")
                               .Add({})),
        steps_per_second(GaugeFamily(r, "rpl_actor_steps_per_second",
                                     "Vehicle steps per second of wall time, all vehicles")
                             .Add({})),
        backpressure_waits(&CounterFamily(r, "rpl_actor_experience_backpressure_waits_total",
                                          "Experience writes that blocked for the writer's "
                                          "max_blocking because the replay service was behind")
                                .Add({})),
        resent_steps(&CounterFamily(r, "rpl_actor_experience_resent_steps_total",
                                    "Experience steps written again from the resend buffer "
                                    "(after a replay restart or reconnect, or an ack stall)")
                          .Add({})),
        dropped_steps(&CounterFamily(r, "rpl_actor_experience_dropped_steps_total",
                                     "Experience steps given up (0: a full resend buffer makes "
                                     "the vehicles wait instead)")
                           .Add({})),
        resend_buffer(&GaugeFamily(r, "rpl_actor_resend_buffer_steps",
                                   "Experience steps written but not yet acknowledged durable "
                                   "by the replay service")
                           .Add({})) {}

  prometheus::Family<prometheus::Gauge>& cycle_mpg;
  prometheus::Family<prometheus::Gauge>& running_mpg;
  prometheus::Family<prometheus::Gauge>& baseline_mpg;
  prometheus::Family<prometheus::Gauge>& accel_rmse;
  prometheus::Family<prometheus::Counter>& shifts;
  prometheus::Family<prometheus::Gauge>& policy_version;
  prometheus::Family<prometheus::Counter>& steps;
  prometheus::Family<prometheus::Counter>& episodes;
  prometheus::Family<prometheus::Counter>& experience_steps;
  prometheus::Counter& versions_applied;
  prometheus::Family<prometheus::Counter>& rejects;
  prometheus::Family<prometheus::Counter>& clamps;
  prometheus::Family<prometheus::Gauge>& peak_torque;
  prometheus::Gauge& fallback;
  prometheus::Counter& fallbacks;
  prometheus::Gauge& actor_version;
  prometheus::Gauge& restored_version;
  prometheus::Counter& state_write_errors;
  prometheus::Gauge& steps_per_second;
  prometheus::Counter* backpressure_waits;
  prometheus::Counter* resent_steps;
  prometheus::Counter* dropped_steps;
  prometheus::Gauge* resend_buffer;
};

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

// The checks of a verified version that depend on this actor: its agent kind, the state it
// reads (sim.observation) and its gearbox. The error carries the reason label and starts with
// "policy version N".
absl::Status CheckFitsActor(const FetchedPolicy& p, policy::AgentKind agent,
                            policy::ObservationMode observation, int num_gears) {
  const std::string where = absl::StrCat("policy version ", p.version);
  if (p.policy.kind != agent) {
    return WithRejectReason(
        absl::FailedPreconditionError(absl::StrCat(where, ": a ",
                                                   policy::AgentKindName(p.policy.kind),
                                                   " policy, this actor runs ",
                                                   policy::AgentKindName(agent))),
        kRejectAgentKind);
  }
  if (absl::Status s = policy::CheckPolicyObservation(p.policy, observation); !s.ok()) {
    return WithRejectReason(absl::FailedPreconditionError(absl::StrCat(where, ": ", s.message())),
                            kRejectObservation);
  }
  if (p.policy.controller.num_gears != num_gears) {
    return WithRejectReason(
        absl::FailedPreconditionError(absl::StrCat(where, ": trained for ",
                                                   p.policy.controller.num_gears,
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
      absl::FailedPreconditionError(absl::StrCat(
          "policy version ", p.version, ": created ", absl::StrFormat("%.1f", age_s),
          " s ago, more than safety.max_policy_age_s ", max_policy_age_s)),
      kRejectExpired);
}

// The verified versions the watch thread hands to the stepping thread.
class PolicyQueue {
 public:
  void Push(FetchedPolicy p) {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back(std::move(p));
  }
  std::optional<FetchedPolicy> Pop() {
    std::lock_guard<std::mutex> lock(mu_);
    if (queue_.empty()) return std::nullopt;
    FetchedPolicy p = std::move(queue_.front());
    queue_.pop_front();
    return p;
  }

 private:
  std::mutex mu_;
  std::deque<FetchedPolicy> queue_;
};

// The watch thread: streams versions, verifies them, queues the good ones; reconnects with
// backoff (100 ms doubling to 5 s) until Stop().
class PolicyWatcher {
 public:
  // Where a restarted actor stands (its state_dir's record): the version recorded as applied
  // and its weights' sha256, and whether the vehicles drive it (false: the record was damaged
  // or failed verification, so the same version with the same bytes is still to be queued).
  struct Resume {
    uint64_t version = 0;
    std::string weights_sha256;
    bool driving = false;
  };

  PolicyWatcher(const ActorConfig& config, policy::ObservationMode observation, int num_gears,
                PolicyQueue* queue, prometheus::Family<prometheus::Counter>* rejects,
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

  absl::Status Start() {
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

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    wake_.notify_all();
    if (client_) client_->Cancel();
    if (thread_.joinable()) thread_.join();
  }
  ~PolicyWatcher() { Stop(); }

 private:
  bool stopping() {
    std::lock_guard<std::mutex> lock(mu_);
    return stopping_;
  }

  // One line naming the version (the message starts with "policy version N") and the reason.
  void Reject(const std::string& reason, const std::string& why) {
    // A reconnect streams the newest version again: count each distinct rejection once.
    if (!rejected_.insert(reason + "|" + why).second) return;
    rejects_->Add({{"reason", reason}}).Increment();
    std::fprintf(stderr, "rpl-actor: %s: rejected policy (reason %s): %s\n",
                 config_.actor_id.c_str(), reason.c_str(), why.c_str());
  }

  bool OnPolicy(absl::StatusOr<FetchedPolicy> p) {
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

  void Run() {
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

  const ActorConfig& config_;
  const policy::ObservationMode observation_;
  const int num_gears_;
  PolicyQueue* const queue_;
  prometheus::Family<prometheus::Counter>* const rejects_;
  const std::shared_ptr<const PolicyTrust> trust_;
  std::unique_ptr<PolicyClient> client_;
  std::thread thread_;
  std::mutex mu_;
  std::condition_variable wake_;
  bool stopping_ = false;  // guarded by mu_
  // Touched by the watch thread only. after_ starts at 0 even for a restarted actor, so that
  // the learner streams its current version and an older one is seen (and counted) as such.
  uint64_t after_ = 0, last_queued_ = 0;
  std::string last_queued_sha256_;
  bool want_same_ = false;
  absl::Duration backoff_ = absl::Milliseconds(100);
  std::set<std::string> rejected_;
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

}  // namespace

std::string ActorIdFromHostName(const std::string& host) {
  std::string id;
  for (char ch : host) {
    const bool ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') ||
                    (ch >= '0' && ch <= '9') || ch == '_' || ch == '.' || ch == '-';
    id += ok ? ch : '-';
  }
  if (id.empty()) return "actor";
  if (id.size() <= kMaxAutoActorIdBytes) return id;
  uint64_t h = 1469598103934665603ULL;  // FNV-1a of the whole name
  for (unsigned char ch : host) h = (h ^ ch) * 1099511628211ULL;
  return absl::StrFormat("%s-%08x", id.substr(0, kMaxAutoActorIdBytes - 9),
                         static_cast<uint32_t>(h ^ (h >> 32)));
}

absl::StatusOr<std::string> ResolveActorId(const std::string& id) {
  if (id != "auto") return id;
  char host[256] = {};
  if (gethostname(host, sizeof host - 1) != 0) {
    return absl::UnavailableError("actor_id: auto: cannot read the host name");
  }
  return ActorIdFromHostName(host);
}

absl::Status ActorConfig::Validate() const {
  if (auto p = FirstProblem(*this)) {
    const std::string field = *p->section ? absl::StrCat(p->section, ".", p->key) : p->key;
    return absl::InvalidArgumentError(absl::StrCat(field, ": ", p->what));
  }
  return absl::OkStatus();
}

absl::StatusOr<ActorConfig> LoadActorConfig(const std::string& path) {
  auto doc = YamlDocument::LoadFile(path);
  if (!doc.ok()) return doc.status();
  ActorConfig c;
  YamlSection root = doc->root();
  root.Read("actor_id", &c.actor_id);
  root.Read("vehicles", &c.vehicles);
  std::string agent = policy::AgentKindName(c.agent);
  root.Read("agent", &agent);
  std::string gear_residual = policy::GearHeadName(c.gear_residual);
  root.Read("gear_residual", &gear_residual);
  root.Read("policy_address", &c.policy_address);
  root.Read("metrics_address", &c.metrics_address);
  root.Read("state_dir", &c.state_dir);
  root.Read("policy_public_keys", &c.policy_public_keys);
  std::string require_signed = "auto";
  root.Read("require_signed", &require_signed);
  YamlSection safety = root.Section("safety");
  safety.Read("max_residual_torque_nm", &c.safety.max_residual_torque_nm);
  safety.Read("min_torque_nm", &c.safety.min_torque_nm);
  safety.Read("max_torque_nm", &c.safety.max_torque_nm);
  safety.Read("max_policy_age_s", &c.safety.max_policy_age_s);
  safety.Read("driver_brake_threshold_mps2", &c.safety.driver_brake_threshold_mps2);
  safety.Read("driver_ttc_limit_s", &c.safety.driver_ttc_limit_s);
  YamlSection dds = root.Section("dds");
  dds.Read("domain_id", &c.domain_id);
  dds.Read("topic", &c.topic);
  dds.Read("telemetry_topic", &c.telemetry_topic);
  root.Read("chunk_steps", &c.chunk_steps);
  root.Read("resend_buffer_steps", &c.resend_buffer_steps);
  root.Read("resend_stall_s", &c.resend_stall_s);
  root.Read("final_ack_timeout_s", &c.final_ack_timeout_s);
  root.Read("routes", &c.routes);
  root.Read("noise", &c.noise);
  root.Read("eval_every_episodes", &c.eval_every_episodes);
  root.Read("max_episodes", &c.max_episodes);
  root.Read("realtime_factor", &c.realtime_factor);
  root.Read("seed", &c.seed);
  fleet_sim::ReadSimConfig(root.Section("sim"), &c.sim);
  ReadTlsConfig(root.Section("tls"), path, &c.tls);
  if (absl::Status s = doc->Finish(); !s.ok()) return s;
  if (absl::Status s = CheckTlsFiles(c.tls); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat(doc->file(), ": ", s.message()));
  }

  auto head = policy::ParseGearHead(gear_residual);
  if (!head.ok())
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", head.status().message()));
  c.gear_residual = *head;
  auto kind = policy::ParseAgentKind(agent);
  if (!kind.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(root.Where("agent"), ": '", agent, "' is neither rl nor rpl"));
  }
  c.agent = *kind;
  if (require_signed == "true") {
    c.require_signed = true;
  } else if (require_signed == "false") {
    c.require_signed = false;
  } else if (require_signed != "auto") {
    return absl::InvalidArgumentError(absl::StrCat(
        root.Where("require_signed"), ": '", require_signed, "' is none of true, false, auto"));
  }
  auto id = ResolveActorId(c.actor_id);
  if (!id.ok()) {
    return absl::UnavailableError(absl::StrCat(root.Where("actor_id"), ": ", id.status().message()));
  }
  c.actor_id = *std::move(id);
  if (!c.state_dir.empty() && std::filesystem::path(c.state_dir).is_relative()) {
    // Relative to the config file's directory, as the tls paths.
    const std::filesystem::path dir = std::filesystem::path(path).parent_path();
    if (!dir.empty()) c.state_dir = (dir / c.state_dir).string();
  }
  if (c.tls.enabled()) {
    // An actor certificate of another actor id would have every policy call refused.
    auto m = LoadTlsMaterial(c.tls.ca_file, c.tls.cert_file, c.tls.key_file);
    auto ident = m.ok() ? CertificateIdentity(m->cert_pem) : m.status();
    if (ident.ok() && ident->role == "actor" && ident->id != c.actor_id) {
      return absl::InvalidArgumentError(absl::StrCat(
          root.Section("tls").Where("cert"), ": ", c.tls.cert_file, " is the certificate of actor '",
          ident->id, "' (", IdentityUri(*ident), "), this actor is '", c.actor_id,
          "': the learner would refuse its vehicles"));
    }
  }
  if (auto p = FirstProblem(c)) {
    const std::string section = p->section;
    const std::string where = section == "dds"      ? dds.Where(p->key)
                              : section == "safety" ? safety.Where(p->key)
                                                    : root.Where(p->key);
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", p->what));
  }
  for (const std::string& r : c.routes) {
    auto cycle = fleet_sim::ResolveCycle(r, c.sim.vehicle.max_road_speed_kmh / 3.6);
    if (!cycle.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(root.Where("routes"), ": '", r, "': ", cycle.status().message()));
    }
  }
  // The keys are read here too, so that --check-config catches a missing or bad one.
  if (auto keys = TrustedKeys::Load(c.policy_public_keys); !keys.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(root.Where("policy_public_keys"), ": ", keys.status().message()));
  }
  return c;
}

std::string ActorConfigSummary(const ActorConfig& c) {
  return absl::StrCat(
      "actor ", c.actor_id, ": ", c.vehicles, " vehicles, agent ", policy::AgentKindName(c.agent),
      ", observation ", c.sim.observation, ", policy ",
      c.policy_address.empty() ? "(none: source only)" : c.policy_address, ", DDS domain ",
      c.domain_id, " topics ", c.topic, " / ", c.telemetry_topic, ", chunk ", c.chunk_steps,
      " steps, resend buffer ", c.resend_buffer_steps, " steps, routes [",
      absl::StrJoin(c.routes, ", "), "], noise ", c.noise ? "on" : "off", ", eval every ",
      c.eval_every_episodes, ", max episodes ", c.max_episodes, ", realtime factor ",
      c.realtime_factor, ", seed ", c.seed, ", trusted keys ", c.policy_public_keys.size(),
      c.requires_signed() ? " (signed only)" : "",
      ", safety residual <= ", c.safety.max_residual_torque_nm, " Nm, torque ",
      c.safety.min_torque_nm, "..", c.safety.max_torque_nm, " Nm, max policy age ",
      c.safety.max_policy_age_s > 0 ? absl::StrCat(c.safety.max_policy_age_s, " s") : "none",
      ", state dir ", c.state_dir.empty() ? "(none: nothing kept across restarts)" : c.state_dir,
      c.policy_address.empty() ? "" : absl::StrCat(", gRPC ", TlsSummary(c.tls)));
}

absl::Status RunActor(const ActorConfig& config, const std::atomic<bool>* stop,
                      const std::function<void(const std::string&)>& print) {
  using namespace fleet_sim;
  const absl::Time run_start = absl::Now();
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (!config.state_dir.empty()) {
    if (absl::Status s = PrepareStateDir(config.state_dir); !s.ok()) return s;
  }
  const int n = config.vehicles;
  const policy::AgentKind kind = config.agent;
  // The state the vehicles report (Validate() checked sim.observation); every policy applied
  // has to read it (CheckFitsActor).
  const absl::StatusOr<policy::ObservationMode> parsed_observation =
      policy::ParseObservationMode(config.sim.observation);
  if (!parsed_observation.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("sim.", parsed_observation.status().message()));
  }
  const policy::ObservationMode observation = *parsed_observation;

  // The world: one cycle per route; vehicle i drives routes[i % routes.size()].
  std::vector<DriveCycle> cycles;
  for (const std::string& r : config.routes) {
    auto cycle = ResolveCycle(r, config.sim.vehicle.max_road_speed_kmh / 3.6);
    if (!cycle.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("routes: '", r, "': ", cycle.status().message()));
    }
    cycles.push_back(*std::move(cycle));
  }
  auto world = World::Create(config.sim, std::move(cycles));
  if (!world.ok()) return world.status();
  const int num_gears = (*world)->num_gears();
  const double fuel_density = config.sim.engine.fuel_density_g_per_l;

  const uint64_t actor_seed = ActorSeed(config.seed, config.actor_id);
  std::vector<VehicleSpec> specs = MakeFleetSpecs(
      config.sim, n, static_cast<int>(config.routes.size()), actor_seed, config.noise);
  // Episode 0 is a training drive unless every episode is an evaluation drive.
  auto is_eval = [&](uint64_t e) {
    return config.eval_every_episodes > 0 &&
           (e + 1) % static_cast<uint64_t>(config.eval_every_episodes) == 0;
  };
  for (int i = 0; i < n; ++i) {
    specs[i].seed = EpisodeSeed(actor_seed, i, 0);
    specs[i].noise = config.noise && !is_eval(0);
  }
  const std::vector<double> baseline = BaselineMpg(*world, specs);
  Fleet fleet(*world, specs, /*auto_reset=*/false);

  auto metrics_server = MetricsServer::Start(config.metrics_address);
  if (!metrics_server.ok()) return metrics_server.status();
  ActorMetrics metrics((*metrics_server)->registry());
  std::vector<VehicleState> vehicles(n);
  for (int i = 0; i < n; ++i) {
    VehicleState& v = vehicles[i];
    v.id = config.vehicle_id(i);
    v.eval = is_eval(0);
    v.rng.set_state(SamplingSeed(actor_seed, i));
    const prometheus::Labels l{{"vehicle", v.id}};
    v.steps_total = &metrics.steps.Add(l);
    v.experience_total = &metrics.experience_steps.Add(l);
    v.shifts_total = &metrics.shifts.Add(l);
    v.version = &metrics.policy_version.Add(l);
    v.running_mpg = &metrics.running_mpg.Add(l);
    v.accel_rmse = &metrics.accel_rmse.Add(l);
    metrics.baseline_mpg.Add(l).Set(baseline[i]);
  }
  PrintLine(print, absl::StrCat("metrics on ", (*metrics_server)->address()));
  for (int i = 0; i < n; ++i) {
    PrintLine(print, absl::StrFormat("baseline %s mpg %.5f", vehicles[i].id, baseline[i]));
  }

  ExperienceWriterOptions wo;
  // A write blocked by back-pressure returns after a second, so that a stop is seen soon.
  wo.max_blocking = absl::Seconds(1);
  wo.domain_id = config.domain_id;
  wo.topic = config.topic;
  wo.chunk_steps = config.chunk_steps;
  wo.resend_buffer_steps = config.resend_buffer_steps;
  wo.resend_stall = absl::Seconds(config.resend_stall_s);
  auto writer = ExperienceWriter::Create(wo);
  if (!writer.ok()) return writer.status();
  auto telemetry = TelemetryWriter::Create(config.domain_id, config.telemetry_topic);
  if (!telemetry.ok()) return telemetry.status();

  // Every reason is exported from the start (at 0), so that sums and rates have series.
  for (const char* r : {kRejectUnsigned, kRejectUnknownKey, kRejectBadSignature, kRejectSha256,
                        kRejectShape, kRejectNonFinite, kRejectMetadata, kRejectMalformed,
                        kRejectAgentKind, kRejectObservation, kRejectGearbox, kRejectOlderVersion,
                        kRejectVersionConflict, kRejectExpired, kRejectStoredState}) {
    metrics.rejects.Add({{"reason", r}});
  }
  prometheus::Counter& clamps_residual = metrics.clamps.Add({{"bound", "residual"}});
  prometheus::Counter& clamps_torque = metrics.clamps.Add({{"bound", "torque"}});
  prometheus::Counter& clamps_gear = metrics.clamps.Add({{"bound", "gear"}});
  prometheus::Counter& clamps_driver = metrics.clamps.Add({{"bound", "driver"}});
  prometheus::Gauge& peak_applied = metrics.peak_torque.Add({{"what", "applied"}});
  prometheus::Gauge& peak_residual = metrics.peak_torque.Add({{"what", "residual"}});
  double peak_applied_nm = 0.0, peak_residual_nm = 0.0;

  auto trust = std::make_shared<PolicyTrust>();
  {
    auto keys = TrustedKeys::Load(config.policy_public_keys);
    if (!keys.ok()) {
      return absl::Status(keys.status().code(),
                          absl::StrCat("policy_public_keys: ", keys.status().message()));
    }
    trust->keys = *std::move(keys);
    trust->require_signed = config.requires_signed();
  }
  // The record of the last version applied before a restart: verified as a downloaded
  // version is, driven from the first step when good.
  std::optional<FetchedPolicy> restored;
  PolicyWatcher::Resume resume;
  if (!config.state_dir.empty()) {
    const std::string file = PolicyStatePath(config.state_dir);
    StoredPolicyState stored = LoadPolicyState(config.state_dir);
    absl::Status problem = stored.problem;
    std::string reason = kRejectStoredState;
    if (stored.found && problem.ok()) {
      absl::StatusOr<FetchedPolicy> p = VerifyPolicyVersion(*stored.message, trust.get());
      if (p.ok()) problem = CheckFitsActor(*p, config.agent, observation, num_gears);
      if (p.ok() && problem.ok()) problem = CheckAge(*p, config.safety.max_policy_age_s);
      if (!p.ok()) problem = p.status();
      if (problem.ok()) {
        restored = *std::move(p);
      } else {
        reason = RejectReasonOf(problem);
        problem = absl::Status(problem.code(), absl::StrCat(file, ": ", problem.message()));
      }
    }
    if (!problem.ok()) {
      metrics.rejects.Add({{"reason", reason}}).Increment();
      const std::string floor =
          stored.header_ok ? absl::StrCat(" newer than (or equal to) ", stored.version,
                                          ", the version recorded as applied")
                           : " (the recorded version number is unreadable)";
      std::fprintf(stderr,
                   "rpl-actor: %s: rejected stored policy state (reason %s): %s; driving the "
                   "source policy until the learner sends a version%s\n",
                   config.actor_id.c_str(), reason.c_str(), std::string(problem.message()).c_str(),
                   floor.c_str());
    }
    if (stored.header_ok) {
      resume = {stored.version, stored.weights_sha256, restored.has_value()};
    }
  }
  metrics.restored_version.Set(restored ? static_cast<double>(restored->version) : 0.0);
  PolicyQueue queue;
  std::unique_ptr<PolicyWatcher> watcher;
  if (!config.policy_address.empty()) {
    watcher = std::make_unique<PolicyWatcher>(config, observation, num_gears, &queue,
                                              &metrics.rejects, trust, resume);
    if (absl::Status s = watcher->Start(); !s.ok()) return s;
  }

  // Nobody would see experience written before a replay service matched (VOLATILE).
  if (!(*writer)->WaitForReader(absl::Seconds(1))) {
    std::fprintf(stderr, "rpl-actor: %s: waiting for a replay service on DDS domain %d topic %s\n",
                 config.actor_id.c_str(), config.domain_id, config.topic.c_str());
    while (!Stopped(stop) && !(*writer)->WaitForReader(absl::Milliseconds(100))) {
    }
  }
  // The replay service's acks of this actor's vehicles (a restarted actor continues their step
  // numbers after what the service holds).
  if (config.resend_buffer_steps > 0 && !Stopped(stop)) {
    (*writer)->WaitForAckWriter(absl::Seconds(2));
  }

  // The policy acting now (none: the source alone).
  std::optional<policy::AgentPolicy> agent;
  uint64_t version = 0;
  int64_t version_create_time_unix_ms = 0;
  policy::ControllerConfig source_controller;  // observation scaling before any policy
  source_controller.num_gears = num_gears;
  if (restored) {
    version = restored->version;
    version_create_time_unix_ms = restored->create_time_unix_ms;
    agent = std::move(restored->policy);
    metrics.actor_version.Set(static_cast<double>(version));
    for (VehicleState& v : vehicles) v.version->Set(static_cast<double>(version));
    std::fprintf(stderr, "rpl-actor: %s: policy version %llu restored from %s (%s, residual %s)\n",
                 config.actor_id.c_str(), static_cast<unsigned long long>(version),
                 PolicyStatePath(config.state_dir).c_str(),
                 agent->actor.ArchitectureString().c_str(), agent->residual_active ? "on" : "off");
    PrintLine(print, absl::StrCat("restored policy version ", version, " from ",
                                  PolicyStatePath(config.state_dir)));
  }
  bool first_step = true;

  const int os = policy::ObservationSize(kind, observation);
  std::vector<double> src_torque(n), torque(n);
  std::vector<int> src_gear(n), gear(n);
  std::vector<policy::VehicleObservation> vobs(n);
  Eigen::MatrixXf obs(os, n);
  StepOutputs out;
  ExperienceStepRecord record;
  record.observation.resize(os);
  // Each vehicle's decision interval (the policy's controller.decision_steps; the source alone:
  // every step) and the transition it makes for replay: column i of `obs` keeps the state of
  // vehicle i's decision, pending[i] the rest of its record until the interval ends.
  std::vector<policy::HeldAction> held(n);
  std::vector<ExperienceStepRecord> pending(n);

  const absl::Duration step_wall = config.realtime_factor > 0
                                       ? absl::Seconds(config.sim.dt_s / config.realtime_factor)
                                       : absl::ZeroDuration();
  absl::Time next_tick = absl::Now();
  absl::Time rate_start = absl::Now();
  int64_t rate_steps = 0;
  absl::Status result;

  int64_t reported_resent = 0;
  auto sync_resend_metrics = [&] {
    const int64_t resent = (*writer)->resent_steps();
    if (resent > reported_resent) {
      metrics.resent_steps->Increment(static_cast<double>(resent - reported_resent));
      reported_resent = resent;
    }
    metrics.resend_buffer->Set(static_cast<double>((*writer)->unacked_steps()));
  };
  auto add_experience = [&](int i) -> absl::Status {
    VehicleState& v = vehicles[i];
    absl::Status s = (*writer)->Add(v.id, v.episode, version, record);
    // Back-pressure: the replay service is behind (its rate limiter waits for the learner).
    // The vehicles wait with it until the pending chunks are written, or until stopped.
    while (absl::IsDeadlineExceeded(s) && !Stopped(stop)) {
      metrics.backpressure_waits->Increment();
      s = (*writer)->WritePending();
    }
    if (!s.ok() && !absl::IsDeadlineExceeded(s)) return s;
    sync_resend_metrics();
    const uint64_t published = (*writer)->next_step(v.id);
    v.experience_total->Increment(static_cast<double>(published - v.reported_experience_steps));
    v.reported_experience_steps = published;
    return absl::OkStatus();
  };

  while (!Stopped(stop) && !fleet.all_finished()) {
    // Apply the next queued version (one per step: every version acts at least one step).
    if (std::optional<FetchedPolicy> p = queue.Pop()) {
      version = p->version;
      version_create_time_unix_ms = p->create_time_unix_ms;
      agent = std::move(p->policy);
      metrics.fallback.Set(0);
      metrics.versions_applied.Increment();
      metrics.actor_version.Set(static_cast<double>(version));
      for (VehicleState& v : vehicles) v.version->Set(static_cast<double>(version));
      std::fprintf(stderr, "rpl-actor: %s: policy version %llu (%s, residual %s)\n",
                   config.actor_id.c_str(), static_cast<unsigned long long>(version),
                   agent->actor.ArchitectureString().c_str(),
                   agent->residual_active ? "on" : "off");
      PrintLine(print, absl::StrCat("applied policy version ", version));
      // Recorded once applied (not when queued), for a restart to resume from.
      if (!config.state_dir.empty() && p->received != nullptr) {
        if (absl::Status s = SavePolicyState(config.state_dir, *p->received); !s.ok()) {
          metrics.state_write_errors.Increment();
          std::fprintf(stderr, "rpl-actor: %s: cannot record policy version %llu: %s\n",
                       config.actor_id.c_str(), static_cast<unsigned long long>(version),
                       std::string(s.message()).c_str());
        }
      }
    }
    // A policy that outlived its age limit gives way to the source policy.
    if (agent && config.safety.max_policy_age_s > 0 &&
        absl::ToUnixMillis(absl::Now()) - version_create_time_unix_ms >
            config.safety.max_policy_age_s * 1000.0) {
      std::fprintf(stderr,
                   "rpl-actor: %s: policy version %llu is older than safety.max_policy_age_s %g "
                   "s: driving the source policy alone\n",
                   config.actor_id.c_str(), static_cast<unsigned long long>(version),
                   config.safety.max_policy_age_s);
      const uint64_t expired_version = version;
      agent.reset();
      version = 0;
      metrics.fallback.Set(1);
      metrics.fallbacks.Increment();
      metrics.actor_version.Set(0);
      for (VehicleState& v : vehicles) v.version->Set(0);
      // After the metrics, so that a reader of this line sees them.
      PrintLine(print, absl::StrCat("fallback to the source policy (version ", expired_version,
                                    " expired)"));
    }
    const policy::ControllerConfig& controller = agent ? agent->controller : source_controller;

    // The transition of vehicle i's decision interval, to replay (training drives only).
    auto emit = [&](int i) -> absl::Status {
      const policy::HeldAction& h = held[i];
      record = pending[i];  // pending records carry no observation: column i has it
      record.observation.assign(obs.col(i).data(), obs.col(i).data() + os);
      record.reward = static_cast<float>(h.reward());
      for (float& t : record.reward_terms) t /= static_cast<float>(h.steps());
      record.plant_steps = h.steps();
      record.done = false;
      held[i].Take();
      return add_experience(i);
    };
    fleet.SourceActions(src_torque.data(), src_gear.data());
    bool any_due = false;
    for (int i = 0; i < n; ++i) {
      vobs[i] = policy::ObserveVehicle(fleet, i, src_torque[i], src_gear[i]);
      // The source alone decides every step: an interval of a policy that gave way ends here.
      if (!agent && !held[i].due()) {
        held[i].Cut();
        if (held[i].pending() && !vehicles[i].eval) {
          if (absl::Status s = emit(i); !s.ok()) {
            result = s;
            break;
          }
        }
        held[i].Take();
      }
      if (!held[i].due()) continue;
      policy::BuildObservation(kind, observation, controller, vobs[i], obs.col(i).data());
      any_due = true;
    }
    if (!result.ok()) break;
    std::optional<policy::HybridDistribution> d;
    if (agent && any_due) d = policy::ActionDistributions(*agent, obs);  // every vehicle at once
    const policy::ActingRule rule = agent ? policy::ActingRule::Of(*agent) : policy::ActingRule{};
    for (int i = 0; i < n; ++i) {
      VehicleState& v = vehicles[i];
      if (fleet.finished(i)) {
        torque[i] = 0.0;
        gear[i] = 0;
        continue;
      }
      const bool decides = held[i].due();
      if (decides && !agent) {
        // The source alone, deterministic, every step.
        policy::ActStep s;
        if (kind == policy::AgentKind::kRpl) {
          s.action = policy::SourceOnlyAction(config.gear_residual, src_gear[i]);
        } else {
          s.action = {std::clamp(src_torque[i] / controller.rl_torque_scale_nm, -1.0, 1.0),
                      src_gear[i] + 1};
        }
        s.command = {src_torque[i], src_gear[i]};
        held[i].Start(s, vobs[i], 1);
      } else if (decides) {
        // The acting rule rpl train and rpl eval use (policy/acting.h), held for the policy's
        // decision interval.
        held[i].Start(policy::Act(rule, *d, i, vobs[i], !v.eval, v.rng), vobs[i],
                      agent->controller.decision_steps);
      }
      policy::TruckCommand cmd = held[i].Command(rule, vobs[i]);
      if (decides) {
        ExperienceStepRecord& p = pending[i];
        p.source_torque_nm = static_cast<float>(src_torque[i]);
        p.source_gear_change = src_gear[i];
        p.action_torque = static_cast<float>(held[i].decision().action.torque);
        p.action_gear = held[i].decision().action.gear;
        p.log_prob = static_cast<float>(held[i].decision().log_prob);
        p.reward_terms = {};
      }
      // The envelope, on every command (source-only ones too): nothing reaches the truck
      // outside it.
      EnvelopeClamps hit;
      const DriverContext driver{fleet.desired_accel_mps2(i), fleet.gap_m(i),
                                 fleet.closing_speed_mps(i)};
      cmd = ApplySafetyEnvelope(config.safety, kind, src_torque[i], fleet.gear(i), num_gears, cmd,
                                &hit, &driver);
      if (hit.driver) clamps_driver.Increment();
      if (hit.residual) clamps_residual.Increment();
      if (hit.torque) clamps_torque.Increment();
      if (hit.gear) clamps_gear.Increment();
      if (std::abs(cmd.torque_nm) > peak_applied_nm) {
        peak_applied_nm = std::abs(cmd.torque_nm);
        peak_applied.Set(peak_applied_nm);
      }
      if (std::abs(hit.residual_nm) > peak_residual_nm) {
        peak_residual_nm = std::abs(hit.residual_nm);
        peak_residual.Set(peak_residual_nm);
      }
      torque[i] = cmd.torque_nm;
      gear[i] = cmd.gear_change;
    }
    if (first_step) {
      first_step = false;
      PrintLine(print, absl::StrCat("first step policy_version ", version, " after_ms ",
                                    absl::ToInt64Milliseconds(absl::Now() - run_start)));
    }
    fleet.Step(torque.data(), gear.data(), &out);

    for (int i = 0; i < n; ++i) {
      VehicleState& v = vehicles[i];
      if (v.done) continue;
      ++v.steps;
      ++rate_steps;
      v.steps_total->Increment();
      ExperienceStepRecord& p = pending[i];
      if (held[i].steps() == 0) {  // the interval's first step: what the truck applied
        p.applied_torque_nm = static_cast<float>(out.applied_torque_nm[i]);
        p.applied_gear_change = out.applied_gear_change[i];
      }
      for (int k = 0; k < kNumRewardTerms; ++k) {
        p.reward_terms[k] += static_cast<float>(std::clamp(out.terms[k][i], 0.0, 1.0));
      }
      held[i].Record(out.reward[i], 1.0);    // the replay service discounts (plant_steps)
      if (fleet.finished(i)) held[i].Cut();  // the episode ended: so does the interval
      if (!held[i].due()) continue;
      if (v.eval) {
        held[i].Take();
        continue;
      }
      if (absl::Status s = emit(i); !s.ok()) {
        result = s;
        break;
      }
    }
    if (!result.ok()) break;

    std::vector<std::pair<int, EpisodeMetrics>> finished = fleet.TakeFinished();
    if (!finished.empty()) {
      // The final states, for bootstrapping (their action fields carry nothing).
      fleet.SourceActions(src_torque.data(), src_gear.data());
    }
    for (const auto& [i, m] : finished) {
      VehicleState& v = vehicles[i];
      if (!v.eval) {
        const policy::VehicleObservation last =
            policy::ObserveVehicle(fleet, i, src_torque[i], src_gear[i]);
        policy::BuildObservation(kind, observation, controller, last, record.observation.data());
        record.source_torque_nm = static_cast<float>(src_torque[i]);
        record.source_gear_change = src_gear[i];
        record.applied_torque_nm = 0.0f;
        record.applied_gear_change = 0;
        record.action_torque = 0.0f;
        record.action_gear = 1;
        record.log_prob = 0.0f;
        record.reward = 0.0f;
        record.reward_terms = {};
        record.plant_steps = 1;
        record.done = true;
        if (absl::Status s = add_experience(i); !s.ok()) {
          result = s;
          break;
        }
      }
      const char* k = v.eval ? "eval" : "train";
      v.distance_m += m.distance_m;
      v.fuel_g += m.fuel_g;
      v.time_s += m.travel_time_s;
      ++v.episodes_finished;
      const double running = MilesPerGallon(v.distance_m, v.fuel_g, fuel_density);
      metrics.cycle_mpg.Add({{"vehicle", v.id}, {"kind", k}}).Set(m.mpg);
      metrics.episodes.Add({{"vehicle", v.id}, {"kind", k}}).Increment();
      v.running_mpg->Set(running);
      v.accel_rmse->Set(m.accel_rmse_mps2);
      v.shifts_total->Increment(m.shifts);
      PrintLine(print,
                absl::StrFormat("episode %s %d %s mpg %.5f accel_rmse_mps2 %.4f shifts %d "
                                "policy_version %d",
                                v.id, v.episode, k, m.mpg, m.accel_rmse_mps2, m.shifts, version));
      VehicleTelemetryRecord t;
      t.vehicle_id = v.id;
      t.policy_version = version;
      t.last_cycle_mpg = m.mpg;
      t.running_mpg = running;
      t.accel_rmse_mps2 = m.accel_rmse_mps2;
      t.shifts = static_cast<uint32_t>(m.shifts);
      t.time_s = v.time_s;
      if (absl::Status s = (*telemetry)->Write(t); !s.ok()) {
        std::fprintf(stderr, "rpl-actor: %s: telemetry: %s\n", v.id.c_str(),
                     std::string(s.message()).c_str());
      }
      // The next episode, or none.
      ++v.episode;
      if (config.max_episodes > 0 && v.episode >= static_cast<uint64_t>(config.max_episodes)) {
        v.done = true;  // stays finished in the fleet
        continue;
      }
      v.eval = is_eval(v.episode);
      fleet.set_noise(i, config.noise && !v.eval);
      fleet.Reset(i, EpisodeSeed(actor_seed, i, v.episode));
    }
    if (!result.ok()) break;

    const absl::Time now = absl::Now();
    if (now - rate_start >= absl::Seconds(1)) {
      metrics.steps_per_second.Set(rate_steps / absl::ToDoubleSeconds(now - rate_start));
      rate_start = now;
      rate_steps = 0;
    }
    if (step_wall > absl::ZeroDuration()) {
      next_tick += step_wall;
      if (next_tick > now) {
        absl::SleepFor(next_tick - now);
      } else if (now - next_tick > absl::Seconds(1)) {
        next_tick = now;  // far behind: do not race to catch up
      }
    }
  }

  if (watcher) watcher->Stop();
  if (absl::Status s = (*writer)->Flush(); !s.ok() && result.ok()) result = s;
  for (VehicleState& v : vehicles) {
    const uint64_t published = (*writer)->next_step(v.id);
    if (published > v.reported_experience_steps) {
      v.experience_total->Increment(static_cast<double>(published - v.reported_experience_steps));
      v.reported_experience_steps = published;
    }
  }
  if (result.ok()) {
    if (absl::Status s = (*writer)->WaitForAcks(absl::Seconds(5)); !s.ok()) {
      std::fprintf(stderr, "rpl-actor: %s: experience not acknowledged: %s\n",
                   config.actor_id.c_str(), std::string(s.message()).c_str());
    }
    // The replay service's acks: everything durable there (resending after a restart of it).
    const absl::Time deadline = absl::Now() + absl::Seconds(config.final_ack_timeout_s);
    absl::Status durable = (*writer)->WaitForDurable(absl::ZeroDuration());
    while (absl::IsDeadlineExceeded(durable) && !Stopped(stop) && absl::Now() < deadline) {
      durable = (*writer)->WaitForDurable(absl::Milliseconds(100));
      sync_resend_metrics();
    }
    sync_resend_metrics();
    if (!durable.ok()) {
      std::fprintf(stderr, "rpl-actor: %s: experience not acknowledged durable: %s\n",
                   config.actor_id.c_str(), std::string(durable.message()).c_str());
    }
  }
  PrintLine(print, absl::StrCat("experience resent_steps ", (*writer)->resent_steps(),
                                " dropped_steps ", (*writer)->dropped_steps(), " unacked_steps ",
                                (*writer)->unacked_steps()));
  for (const VehicleState& v : vehicles) {
    PrintLine(print, absl::StrCat("final ", v.id, " steps ", v.steps, " experience_steps ",
                                  v.reported_experience_steps, " episodes ", v.episodes_finished));
  }
  return result;
}

}  // namespace rpl::actor
