// rpl-replay --config FILE: the replay service as its own process. Reads the fleet's experience
// stream from DDS into a replay table (restored from its checkpoint when the file exists),
// serves it over gRPC (ReplayService, health, reflection), checkpoints it every
// checkpoint.period_s and on SIGINT / SIGTERM, then exits 0. With durability.dir, every
// accepted chunk is also written to a write-ahead log there before it is acknowledged, and the
// checkpoints are snapshots in that directory: a restart (even after kill -9) recovers the table
// and the per-vehicle accounting from the newest snapshot plus the log. Prints "listening on HOST:PORT"
// on stdout once serving. Exit codes: 0 ok, 1 runtime error, 2 bad command line or config.
#include <signal.h>
#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "common/service_main.h"
#include "common/yaml_config.h"
#include "policy/controller.h"
#include "replay/dds_ingest.h"
#include "replay/replay_metrics.h"
#include "replay/replay_service.h"
#include "replay/table.h"

namespace rpl::replay {
namespace {

constexpr char kUsage[] =
    "usage: rpl-replay --config FILE [--check-config]\n"
    "  Runs the replay service: DDS experience ingest -> replay table -> gRPC ReplayService.\n"
    "  See deploy/config/replay.yaml for every setting.\n"
    "  --check-config   loads and validates the config, prints its summary, exits 0 (2: bad)\n";

struct ReplayConfig {
  std::string listen_address = "127.0.0.1:0";
  std::string metrics_address = "127.0.0.1:0";  // empty: no metrics endpoint
  int domain_id = 0;
  std::string topic = "rpl_experience";
  int max_pending_chunks = 1024;
  std::string agent = "rpl";  // rl: 4 observation floats, rpl: 6 (paper state)
  // The agents' state (SimConfig::observation): paper, or eco_assist (3 floats more).
  std::string observation = "eco_assist";
  int sequence_length = 16;
  double discount = 0.99;
  int max_size = 1'000'000;
  uint64_t seed = 0;
  int min_size_to_sample = 1;
  double samples_per_insert = 0.0;
  double error_buffer = 0.0;
  std::string checkpoint_path;  // empty: no checkpoints
  double checkpoint_period_s = 300.0;
  std::string durability_dir;  // empty: no write-ahead log
  std::string fsync = "every_chunk";
  int fsync_interval_ms = 100;
  int segment_mb = 64;
  int max_held_chunks = 256;
  double hold_timeout_s = 10.0;
  TlsConfig tls;  // the tls section (common/tls.h)

  // Floats per observation, as policy/controller.h ObservationSize gives them.
  int obs_size() const {
    return policy::ObservationSize(agent == "rl" ? policy::AgentKind::kRl : policy::AgentKind::kRpl,
                                   observation == "paper" ? policy::ObservationMode::kPaper
                                                          : policy::ObservationMode::kEcoAssist);
  }
};

// "file:line: field: what" for a value that fails validation.
absl::Status Bad(const YamlSection& section, const char* key, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(section.Where(key), ": ", what));
}

absl::StatusOr<ReplayConfig> LoadReplayConfig(const std::string& path) {
  auto doc = YamlDocument::LoadFile(path);
  if (!doc.ok()) return doc.status();
  ReplayConfig c;
  YamlSection root = doc->root();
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
  if (absl::Status s = doc->Finish(); !s.ok()) return s;
  if (absl::Status s = CheckTlsFiles(c.tls); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat(doc->file(), ": ", s.message()));
  }

  if (c.listen_address.rfind(':') == std::string::npos) {
    return Bad(root, "listen_address", absl::StrCat("'", c.listen_address, "' is not host:port"));
  }
  if (!c.metrics_address.empty() && c.metrics_address.rfind(':') == std::string::npos) {
    return Bad(root, "metrics_address",
               absl::StrCat("'", c.metrics_address, "' is not host:port"));
  }
  if (c.domain_id < 0 || c.domain_id > 230) {
    return Bad(dds, "domain_id", absl::StrCat(c.domain_id, " is outside 0..230"));
  }
  if (c.topic.empty()) return Bad(dds, "topic", "is empty");
  if (c.max_pending_chunks < 1) {
    return Bad(dds, "max_pending_chunks", absl::StrCat(c.max_pending_chunks, " has to be >= 1"));
  }
  if (c.agent != "rl" && c.agent != "rpl") {
    return Bad(root, "agent", absl::StrCat("'", c.agent, "' is neither rl nor rpl"));
  }
  if (c.observation != "paper" && c.observation != "eco_assist") {
    return Bad(root, "observation",
               absl::StrCat("'", c.observation, "' is neither paper nor eco_assist"));
  }
  if (c.sequence_length < 2) {
    return Bad(root, "sequence_length", absl::StrCat(c.sequence_length, " has to be >= 2"));
  }
  if (!(c.discount > 0.0 && c.discount <= 1.0)) {
    return Bad(root, "discount", absl::StrCat(c.discount, " is outside (0, 1]"));
  }
  if (c.max_size < 1) return Bad(table, "max_size", absl::StrCat(c.max_size, " < 1"));
  if (c.min_size_to_sample < 1 || c.min_size_to_sample > c.max_size) {
    return Bad(rl, "min_size_to_sample",
               absl::StrCat(c.min_size_to_sample, " is outside 1..table.max_size"));
  }
  if (!std::isfinite(c.samples_per_insert)) {
    return Bad(rl, "samples_per_insert", "is not finite");
  }
  if (c.samples_per_insert > 0 &&
      !(c.error_buffer >= std::max(1.0, c.samples_per_insert) && std::isfinite(c.error_buffer))) {
    return Bad(rl, "error_buffer",
               absl::StrCat(c.error_buffer, " has to be >= max(1, samples_per_insert)"));
  }
  if (!(c.checkpoint_period_s > 0.0) || !std::isfinite(c.checkpoint_period_s)) {
    return Bad(ck, "period_s", absl::StrCat(c.checkpoint_period_s, " has to be > 0"));
  }
  if (c.max_held_chunks < 0) {
    return Bad(dds, "max_held_chunks", absl::StrCat(c.max_held_chunks, " has to be >= 0"));
  }
  if (!(c.hold_timeout_s > 0.0) || !std::isfinite(c.hold_timeout_s)) {
    return Bad(dds, "hold_timeout_s", absl::StrCat(c.hold_timeout_s, " has to be > 0"));
  }
  if (c.fsync != "every_chunk" && c.fsync != "interval") {
    return Bad(du, "fsync", absl::StrCat("'", c.fsync, "' is neither every_chunk nor interval"));
  }
  if (c.fsync_interval_ms < 1 || c.fsync_interval_ms > 60000) {
    return Bad(du, "fsync_interval_ms", absl::StrCat(c.fsync_interval_ms, " is outside 1..60000"));
  }
  if (c.segment_mb < 1 || c.segment_mb > 4096) {
    return Bad(du, "segment_mb", absl::StrCat(c.segment_mb, " is outside 1..4096"));
  }
  return c;
}

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "rpl-replay: %s\n", std::string(s.message()).c_str());
  return absl::IsInvalidArgument(s) || absl::IsNotFound(s) ? 2 : 1;
}

absl::Status Checkpoint(const Table& table, const std::string& path) {
  const absl::Time start = absl::Now();
  absl::Status s = table.Save(path);
  if (s.ok()) {
    std::fprintf(stderr, "rpl-replay: checkpoint of %lld sequences to %s (%.0f ms)\n",
                 static_cast<long long>(table.size()), path.c_str(),
                 absl::ToDoubleMilliseconds(absl::Now() - start));
  } else {
    std::fprintf(stderr, "rpl-replay: checkpoint failed: %s\n", std::string(s.message()).c_str());
  }
  return s;
}

int CheckConfig(const std::string& config_path) {
  auto config = LoadReplayConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  const ReplayConfig& c = *config;
  std::cout << "config ok: listen " << c.listen_address << ", metrics "
            << (c.metrics_address.empty() ? "(none)" : c.metrics_address) << ", DDS domain "
            << c.domain_id << " topic " << c.topic << ", agent " << c.agent << ", observation "
            << c.observation << " (" << c.obs_size() << " floats), sequences " << c.sequence_length
            << ", max " << c.max_size << ", checkpoint "
            << (c.checkpoint_path.empty() ? "(none)" : c.checkpoint_path) << ", durability "
            << (c.durability_dir.empty() ? "(none)"
                                         : absl::StrCat(c.durability_dir, " fsync ", c.fsync))
            << ", " << TlsSummary(c.tls) << std::endl;
  return 0;
}

int Run(const std::string& config_path) {
  // Block the stop signals in every thread (gRPC's and DDS's inherit this mask); the main
  // thread waits for them.
  sigset_t stop;
  sigemptyset(&stop);
  sigaddset(&stop, SIGINT);
  sigaddset(&stop, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop, nullptr);
  // A shell starts background jobs with SIGINT ignored, and an ignored signal is discarded
  // even while blocked: restore the default so that sigtimedwait sees it.
  signal(SIGINT, SIG_DFL);
  signal(SIGTERM, SIG_DFL);

  auto config = LoadReplayConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  const ReplayConfig& c = *config;

  TableOptions topt;
  topt.max_size = c.max_size;
  topt.spec = {c.sequence_length, c.obs_size() + 5};
  topt.rate_limiter.min_size_to_sample = c.min_size_to_sample;
  topt.rate_limiter.samples_per_insert = c.samples_per_insert;
  topt.rate_limiter.error_buffer = c.error_buffer;
  topt.seed = c.seed;
  absl::StatusOr<std::unique_ptr<Table>> table;
  std::error_code ec;
  if (const std::filesystem::path dir = std::filesystem::path(c.checkpoint_path).parent_path();
      !c.checkpoint_path.empty() && !dir.empty()) {
    std::filesystem::create_directories(dir, ec);
    if (ec) {
      return Fail(absl::UnavailableError(
          absl::StrCat("checkpoint.path: cannot create ", dir.string(), ": ", ec.message())));
    }
  }
  if (!c.durability_dir.empty()) {
    table = LoadSnapshotTable(c.durability_dir, topt);
    if (!table.ok()) return Fail(table.status());
    if (*table != nullptr) {
      std::fprintf(stderr, "rpl-replay: restored %lld sequences from the snapshot in %s\n",
                   static_cast<long long>((*table)->size()), c.durability_dir.c_str());
    }
  }
  if (table.ok() && *table != nullptr) {
    // From the durability snapshot.
  } else if (!c.checkpoint_path.empty() && std::filesystem::exists(c.checkpoint_path, ec)) {
    table = Table::Load(c.checkpoint_path, topt);
    if (!table.ok()) return Fail(table.status());
    std::fprintf(stderr, "rpl-replay: restored %lld sequences from %s\n",
                 static_cast<long long>((*table)->size()), c.checkpoint_path.c_str());
  } else {
    table = Table::Create(topt);
    if (!table.ok()) return Fail(table.status());
  }

  IngestOptions io;
  io.domain_id = c.domain_id;
  io.topic = c.topic;
  io.max_pending_chunks = c.max_pending_chunks;
  io.obs_size = c.obs_size();
  io.sequence_length = c.sequence_length;
  io.discount = c.discount;
  io.max_held_chunks = c.max_held_chunks;
  io.hold_timeout = absl::Seconds(c.hold_timeout_s);
  io.log.dir = c.durability_dir;
  io.log.fsync = c.fsync == "interval" ? FsyncPolicy::kInterval : FsyncPolicy::kEveryChunk;
  io.log.fsync_interval = absl::Milliseconds(c.fsync_interval_ms);
  io.log.segment_bytes = static_cast<int64_t>(c.segment_mb) << 20;
  auto ingest = ExperienceIngest::Create(io, table->get());
  if (!ingest.ok()) return Fail(ingest.status());

  if (c.tls.unset()) std::fprintf(stderr, "rpl-replay: warning: gRPC %s\n", TlsSummary(c.tls).c_str());
  auto server = ReplayServer::Start(table->get(), ingest->get(),
                                    {.listen_address = c.listen_address, .tls = c.tls});
  if (!server.ok()) {
    (*ingest)->Stop();
    return Fail(server.status());
  }
  std::unique_ptr<MetricsServer> metrics;
  if (!c.metrics_address.empty()) {
    auto m = MetricsServer::Start(c.metrics_address);
    if (!m.ok()) {
      (*server)->Shutdown();
      (*ingest)->Stop();
      return Fail(m.status());
    }
    metrics = std::move(*m);
    metrics->Register(
        std::make_shared<ReplayMetrics>(table->get(), ingest->get(), &(*server)->service()));
  }
  std::cout << "listening on " << (*server)->address() << std::endl;
  if (metrics) std::cout << "metrics on " << metrics->address() << std::endl;
  std::fprintf(stderr,
               "rpl-replay: DDS domain %d topic %s, agent %s, observation %s (%d floats), "
               "sequences %d x %d, max %d\n",
               c.domain_id, c.topic.c_str(), c.agent.c_str(), c.observation.c_str(), c.obs_size(),
               c.sequence_length, c.obs_size() + 5, c.max_size);

  const absl::Duration period = absl::Seconds(c.checkpoint_period_s);
  absl::Time next_checkpoint = absl::Now() + period;
  int sig = 0;
  while (true) {
    const absl::Duration left = std::max(absl::ZeroDuration(), next_checkpoint - absl::Now());
    const timespec ts = absl::ToTimespec(left);
    sig = sigtimedwait(&stop, nullptr, &ts);
    if (sig == SIGINT || sig == SIGTERM) break;
    if (sig < 0 && errno == EAGAIN) {
      if (!c.durability_dir.empty()) {
        if (absl::Status s = (*ingest)->Snapshot(); !s.ok()) {
          std::fprintf(stderr, "rpl-replay: snapshot failed: %s\n",
                       std::string(s.message()).c_str());
        }
      }
      if (!c.checkpoint_path.empty()) Checkpoint(**table, c.checkpoint_path).IgnoreError();
      next_checkpoint = absl::Now() + period;
    }
  }
  std::fprintf(stderr, "rpl-replay: %s, shutting down\n", sig == SIGINT ? "SIGINT" : "SIGTERM");
  metrics.reset();
  (*server)->Shutdown();
  (*ingest)->Stop();
  int rc = 0;
  if (!c.durability_dir.empty()) {
    if (absl::Status s = (*ingest)->Snapshot(); !s.ok()) {
      // The log still holds everything since the last snapshot: nothing is lost.
      std::fprintf(stderr, "rpl-replay: snapshot failed: %s\n", std::string(s.message()).c_str());
      rc = 1;
    }
  }
  (*table)->Close();
  if (!c.checkpoint_path.empty()) {
    if (absl::Status s = Checkpoint(**table, c.checkpoint_path); !s.ok()) return 1;
  }
  return rc;
}

}  // namespace
}  // namespace rpl::replay

int main(int argc, char** argv) {
  rpl::ServiceMain(argc, argv, "rpl-replay", rpl::replay::kUsage, {},
                   [](const rpl::ServiceArgs& args) {
                     return args.check_only ? rpl::replay::CheckConfig(args.config)
                                            : rpl::replay::Run(args.config);
                   });
}
