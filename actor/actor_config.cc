#include "actor/actor_config.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "common/signing.h"
#include "common/status_macros.h"
#include "common/yaml_config.h"
#include "fleet_sim/cycle.h"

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
  if (c.resend_buffer_steps < 0 ||
      (c.resend_buffer_steps > 0 && c.resend_buffer_steps < c.chunk_steps)) {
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
    return absl::UnavailableError(
        absl::StrCat(root.Where("actor_id"), ": ", id.status().message()));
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
          root.Section("tls").Where("cert"), ": ", c.tls.cert_file,
          " is the certificate of actor '", ident->id, "' (", IdentityUri(*ident),
          "), this actor is '", c.actor_id, "': the learner would refuse its vehicles"));
    }
  }
  // Validate names the dotted field; the message points at its line.
  RETURN_IF_ERROR(root.AtField(c.Validate()));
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

}  // namespace rpl::actor
