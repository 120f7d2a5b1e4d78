#include "replay/replay_config.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "common/yaml_config.h"
#include "policy/controller.h"

namespace rpl::replay {
namespace {

absl::Status Bad(const char* field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

bool HasPort(const std::string& address) { return address.rfind(':') != std::string::npos; }

}  // namespace

int ReplayConfig::obs_size() const {
  return policy::ObservationSize(agent == "rl" ? policy::AgentKind::kRl : policy::AgentKind::kRpl,
                                 observation == "paper" ? policy::ObservationMode::kPaper
                                                        : policy::ObservationMode::kEcoAssist);
}

absl::Status ReplayConfig::Validate() const {
  if (!HasPort(listen_address)) {
    return Bad("listen_address", absl::StrCat("'", listen_address, "' is not host:port"));
  }
  if (!metrics_address.empty() && !HasPort(metrics_address)) {
    return Bad("metrics_address", absl::StrCat("'", metrics_address, "' is not host:port"));
  }
  if (domain_id < 0 || domain_id > 230) {
    return Bad("dds.domain_id", absl::StrCat(domain_id, " is outside 0..230"));
  }
  if (topic.empty()) return Bad("dds.topic", "is empty");
  if (max_pending_chunks < 1) {
    return Bad("dds.max_pending_chunks", absl::StrCat(max_pending_chunks, " has to be >= 1"));
  }
  if (agent != "rl" && agent != "rpl") {
    return Bad("agent", absl::StrCat("'", agent, "' is neither rl nor rpl"));
  }
  if (observation != "paper" && observation != "eco_assist") {
    return Bad("observation", absl::StrCat("'", observation, "' is neither paper nor eco_assist"));
  }
  if (sequence_length < 2) {
    return Bad("sequence_length", absl::StrCat(sequence_length, " has to be >= 2"));
  }
  if (!(discount > 0.0 && discount <= 1.0)) {
    return Bad("discount", absl::StrCat(discount, " is outside (0, 1]"));
  }
  if (max_size < 1) return Bad("table.max_size", absl::StrCat(max_size, " < 1"));
  if (min_size_to_sample < 1 || min_size_to_sample > max_size) {
    return Bad("rate_limiter.min_size_to_sample",
               absl::StrCat(min_size_to_sample, " is outside 1..table.max_size"));
  }
  if (!std::isfinite(samples_per_insert)) {
    return Bad("rate_limiter.samples_per_insert", "is not finite");
  }
  if (samples_per_insert > 0 &&
      !(error_buffer >= std::max(1.0, samples_per_insert) && std::isfinite(error_buffer))) {
    return Bad("rate_limiter.error_buffer",
               absl::StrCat(error_buffer, " has to be >= max(1, samples_per_insert)"));
  }
  if (!(checkpoint_period_s > 0.0) || !std::isfinite(checkpoint_period_s)) {
    return Bad("checkpoint.period_s", absl::StrCat(checkpoint_period_s, " has to be > 0"));
  }
  if (max_held_chunks < 0) {
    return Bad("dds.max_held_chunks", absl::StrCat(max_held_chunks, " has to be >= 0"));
  }
  if (!(hold_timeout_s > 0.0) || !std::isfinite(hold_timeout_s)) {
    return Bad("dds.hold_timeout_s", absl::StrCat(hold_timeout_s, " has to be > 0"));
  }
  if (fsync != "every_chunk" && fsync != "interval") {
    return Bad("durability.fsync",
               absl::StrCat("'", fsync, "' is neither every_chunk nor interval"));
  }
  if (fsync_interval_ms < 1 || fsync_interval_ms > 60000) {
    return Bad("durability.fsync_interval_ms",
               absl::StrCat(fsync_interval_ms, " is outside 1..60000"));
  }
  if (segment_mb < 1 || segment_mb > 4096) {
    return Bad("durability.segment_mb", absl::StrCat(segment_mb, " is outside 1..4096"));
  }
  return tls.Validate();  // "tls.FIELD ..."
}

absl::StatusOr<ReplayConfig> LoadReplayConfig(const std::string& path) {
  ASSIGN_OR_RETURN(YamlDocument doc, YamlDocument::LoadFile(path));
  ReplayConfig c;
  YamlSection root = doc.root();
  root.Read("listen_address", &c.listen_address);
  root.Read("metrics_address", &c.metrics_address);
  YamlSection dds = root.Section("dds");
  dds.Read("domain_id", &c.domain_id);
  dds.Read("topic", &c.topic);
  dds.Read("max_pending_chunks", &c.max_pending_chunks);
  dds.Read("max_held_chunks", &c.max_held_chunks);
  dds.Read("hold_timeout_s", &c.hold_timeout_s);
  root.Read("agent", &c.agent);
  root.Read("observation", &c.observation);
  root.Read("sequence_length", &c.sequence_length);
  root.Read("discount", &c.discount);
  YamlSection table = root.Section("table");
  table.Read("max_size", &c.max_size);
  table.Read("seed", &c.seed);
  YamlSection rl = root.Section("rate_limiter");
  rl.Read("min_size_to_sample", &c.min_size_to_sample);
  rl.Read("samples_per_insert", &c.samples_per_insert);
  rl.Read("error_buffer", &c.error_buffer);
  YamlSection ck = root.Section("checkpoint");
  ck.Read("path", &c.checkpoint_path);
  ck.Read("period_s", &c.checkpoint_period_s);
  YamlSection du = root.Section("durability");
  du.Read("dir", &c.durability_dir);
  du.Read("fsync", &c.fsync);
  du.Read("fsync_interval_ms", &c.fsync_interval_ms);
  du.Read("segment_mb", &c.segment_mb);
  ReadTlsConfig(root.Section("tls"), path, &c.tls);
  RETURN_IF_ERROR(doc.Finish());
  RETURN_IF_ERROR(root.AtField(c.Validate()));
  if (absl::Status s = CheckTlsFiles(c.tls); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat(doc.file(), ": ", s.message()));
  }
  return c;
}

std::string ReplayConfigSummary(const ReplayConfig& c) {
  return absl::StrCat(
      "listen ", c.listen_address, ", metrics ",
      c.metrics_address.empty() ? "(none)" : c.metrics_address, ", DDS domain ", c.domain_id,
      " topic ", c.topic, ", agent ", c.agent, ", observation ", c.observation, " (", c.obs_size(),
      " floats), sequences ", c.sequence_length, ", max ", c.max_size, ", checkpoint ",
      c.checkpoint_path.empty() ? "(none)" : c.checkpoint_path, ", durability ",
      c.durability_dir.empty() ? "(none)" : absl::StrCat(c.durability_dir, " fsync ", c.fsync),
      ", ", TlsSummary(c.tls));
}

}  // namespace rpl::replay
