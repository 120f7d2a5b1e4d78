// rpl-actor's settings (deploy/config/actor.yaml documents every key): the config, its
// validation, its loader and the actor id rules.
#ifndef RPL_ACTOR_ACTOR_CONFIG_H_
#define RPL_ACTOR_ACTOR_CONFIG_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "actor/safety_envelope.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "policy/controller.h"
#include "policy/hybrid_policy.h"

namespace rpl::actor {

struct ActorConfig {
  // Names this actor; vehicle i is "<actor_id>-v<i>". 1..58 bytes of [A-Za-z0-9_.-]. Default a0.
  // In a config file (and rpl-actor --actor-id) the value `auto` means this host's name
  // (ActorIdFromHostName): each replica of a container or pod names itself.
  std::string actor_id = "a0";
  // Trucks in this process, 1..1024. Default 4.
  int vehicles = 4;
  // rpl (residual) or rl (from scratch); must match the published policies (a version of the
  // other kind is rejected). Default rpl.
  policy::AgentKind agent = policy::AgentKind::kRpl;
  // RPL: the gear head (prior or summed, policy/hybrid_policy.h) that steps driven before the
  // first policy are recorded under; once a policy is running, its own head. It must match the
  // learner's mpo.gear_residual. Default prior.
  policy::GearHead gear_residual = policy::GearHead::kPrior;
  // The learner's PolicyService, "host:port"; empty: drive the source policy only (or the
  // version recorded in state_dir, when it holds a good one). Default empty.
  std::string policy_address;
  // Public keys (PEM files; `rpl keygen` writes policy_signing_key.pub.pem) whose signatures
  // this actor trusts on published versions (docs/security.md). Empty (the default):
  // signatures are not checked.
  std::vector<std::string> policy_public_keys;
  // Reject unsigned versions. Unset (YAML `auto`, the default): true exactly when
  // policy_public_keys is set. true without keys is an error.
  std::optional<bool> require_signed;
  // The envelope every command is held in, and the policy age limit (actor/safety_envelope.h).
  SafetyConfig safety;
  // Transport security toward the PolicyService (common/tls.h): tls.cert is this actor's client
  // certificate, spiffe://rpl/<fleet>/actor/<actor_id>. Default: plaintext (with a warning).
  TlsConfig tls = {};
  // Non-volatile state (actor/policy_state.h): when set, the last policy version applied is
  // recorded in this directory (created when missing) right after it is applied, atomically
  // (a kill -9 at any moment leaves the old record or the new one), and read at start: a
  // record that verifies as a downloaded version would (signature, digest, shape, finiteness,
  // agent kind, gearbox, safety.max_policy_age_s) is driven from the first step, and the watch
  // refuses every version older than it (older_version) or the same number with other bytes
  // (version_conflict). A damaged or failing record is counted in
  // rpl_actor_policy_rejects_total (stored_state, or the verification's reason), logged with
  // the file and what is wrong, and the vehicles start on the source policy, still refusing
  // versions older than the recorded number when that is readable. One directory per actor
  // (not shared between processes). In a config file a relative path is relative to the
  // file's directory; rpl-actor --state-dir overrides it. Empty (the default): nothing kept, a
  // restarted actor starts from the source policy and accepts whatever the learner serves.
  std::string state_dir;
  // Where the Prometheus endpoint listens, "host:port" (port 0: a free port). Default
  // 127.0.0.1:0.
  std::string metrics_address = "127.0.0.1:0";
  // DDS domain (0..230) and the topics of the experience stream and the telemetry.
  int domain_id = 0;
  std::string topic = "rpl_experience";
  std::string telemetry_topic = "rpl_telemetry";
  // Steps per experience chunk, 1..4096. Default 25 (5 s of driving at 0.2 s a step).
  int chunk_steps = 25;
  // Experience steps kept until the replay service acknowledges them durable, to resend after
  // it restarts or the network heals (actor/experience_writer.h). When full, the vehicles wait
  // (back-pressure); nothing is dropped. 0: no resend buffer (and no waiting for acks), >= 0
  // and, when > 0, >= chunk_steps. Default 50000 (about 5 MB).
  int resend_buffer_steps = 50000;
  // Resend the unacknowledged steps when no ack came for this long (s), > 0. Default 3.
  double resend_stall_s = 3.0;
  // At the end of the run, how long to wait for the last acks (resending as needed), >= 0.
  // Default 30.
  double final_ack_timeout_s = 30.0;
  // Routes (cycle specs as `rpl eval --cycle` takes them: a name, a CSV path, or several joined
  // by '+'); vehicle i drives routes[i % routes.size()]. At least one. Default [ftp75+hudds].
  std::vector<std::string> routes = {"ftp75+hudds"};
  // Lead-vehicle noise on training drives. Default true.
  bool noise = true;
  // Every k-th episode of a vehicle (episodes k-1, 2k-1, ...) is an evaluation drive; 0: never.
  // Default 5.
  int eval_every_episodes = 5;
  // Episodes per vehicle (training and evaluation together); 0: until stopped. When every
  // vehicle has driven its episodes the actor flushes and returns. Default 0.
  int max_episodes = 0;
  // Pacing: 0 as fast as possible, 1 real time (sim.dt_s of wall time a step), N: N times real
  // time. >= 0. Default 0.
  double realtime_factor = 0.0;
  // Vehicle i's noise seeds, vehicle parameters and sampling seed derive from (seed, actor_id,
  // i). Default 1.
  uint64_t seed = 1;
  // The simulated truck (sim.fleet: the ranges the vehicles' parameters are drawn from).
  fleet_sim::SimConfig sim;

  std::string vehicle_id(int i) const { return actor_id + "-v" + std::to_string(i); }
  bool requires_signed() const { return require_signed.value_or(!policy_public_keys.empty()); }

  // OK, or InvalidArgument naming the first bad field and its value ("vehicles (0) has to be
  // in 1..1024"). Routes are not resolved here (RunActor and LoadActorConfig do).
  absl::Status Validate() const;
};

// The longest actor id that `auto` yields: vehicle ids "<id>-v<i>" stay far inside the 64-byte
// DDS key.
inline constexpr size_t kMaxAutoActorIdBytes = 40;

// An actor id from a host name: every byte outside [A-Za-z0-9_.-] becomes '-', an empty name
// becomes "actor", and a name longer than kMaxAutoActorIdBytes keeps its first 31 bytes plus
// '-' and 8 hex digits of a hash of the whole name (so distinct long names stay distinct).
std::string ActorIdFromHostName(const std::string& host);

// `id` itself, or for "auto" ActorIdFromHostName(this host's name); Unavailable when the host
// name cannot be read.
absl::StatusOr<std::string> ResolveActorId(const std::string& id);

// Loads and validates an actor config (every key above at the top level, dds.domain_id,
// dds.topic, dds.telemetry_topic, and a `sim` section as fleet_sim's ReadSimConfig reads it).
// Unknown keys are rejected. Errors (InvalidArgument, NotFound for a missing file) name the file,
// the line and the field; every route is resolved, so an unknown route is an error here.
absl::StatusOr<ActorConfig> LoadActorConfig(const std::string& path);

// One line describing the config, for start-up logs.
std::string ActorConfigSummary(const ActorConfig& config);

}  // namespace rpl::actor

#endif  // RPL_ACTOR_ACTOR_CONFIG_H_
