#include "replay/replay_process.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/metrics.h"
#include "replay/dds_ingest.h"
#include "replay/replay_metrics.h"
#include "replay/replay_service.h"
#include "replay/table.h"

namespace rpl::replay {
namespace {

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

}  // namespace

absl::Status RunReplay(const ReplayConfig& c, const std::atomic<bool>* stop,
                       const ReplayCallbacks& callbacks) {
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
      return absl::UnavailableError(
          absl::StrCat("checkpoint.path: cannot create ", dir.string(), ": ", ec.message()));
    }
  }
  if (!c.durability_dir.empty()) {
    table = LoadSnapshotTable(c.durability_dir, topt);
    if (!table.ok()) return table.status();
    if (*table != nullptr) {
      std::fprintf(stderr, "rpl-replay: restored %lld sequences from the snapshot in %s\n",
                   static_cast<long long>((*table)->size()), c.durability_dir.c_str());
    }
  }
  if (table.ok() && *table != nullptr) {
    // From the durability snapshot.
  } else if (!c.checkpoint_path.empty() && std::filesystem::exists(c.checkpoint_path, ec)) {
    table = Table::Load(c.checkpoint_path, topt);
    if (!table.ok()) return table.status();
    std::fprintf(stderr, "rpl-replay: restored %lld sequences from %s\n",
                 static_cast<long long>((*table)->size()), c.checkpoint_path.c_str());
  } else {
    table = Table::Create(topt);
    if (!table.ok()) return table.status();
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
  if (!ingest.ok()) return ingest.status();

  if (c.tls.unset())
    std::fprintf(stderr, "rpl-replay: warning: gRPC %s\n", TlsSummary(c.tls).c_str());
  auto server = ReplayServer::Start(table->get(), ingest->get(),
                                    {.listen_address = c.listen_address, .tls = c.tls});
  if (!server.ok()) {
    (*ingest)->Stop();
    return server.status();
  }
  std::unique_ptr<MetricsServer> metrics;
  if (!c.metrics_address.empty()) {
    auto m = MetricsServer::Start(c.metrics_address);
    if (!m.ok()) {
      (*server)->Shutdown();
      (*ingest)->Stop();
      return m.status();
    }
    metrics = std::move(*m);
    metrics->Register(
        std::make_shared<ReplayMetrics>(table->get(), ingest->get(), &(*server)->service()));
  }
  if (callbacks.on_listening) callbacks.on_listening((*server)->address());
  if (metrics && callbacks.on_metrics) callbacks.on_metrics(metrics->address());
  std::fprintf(stderr,
               "rpl-replay: DDS domain %d topic %s, agent %s, observation %s (%d floats), "
               "sequences %d x %d, max %d\n",
               c.domain_id, c.topic.c_str(), c.agent.c_str(), c.observation.c_str(), c.obs_size(),
               c.sequence_length, c.obs_size() + 5, c.max_size);

  const absl::Duration period = absl::Seconds(c.checkpoint_period_s);
  absl::Time next_checkpoint = absl::Now() + period;
  while (!stop->load()) {
    absl::SleepFor(std::min(absl::Milliseconds(100),
                            std::max(absl::ZeroDuration(), next_checkpoint - absl::Now())));
    if (absl::Now() < next_checkpoint || stop->load()) continue;
    if (!c.durability_dir.empty()) {
      if (absl::Status s = (*ingest)->Snapshot(); !s.ok()) {
        std::fprintf(stderr, "rpl-replay: snapshot failed: %s\n", std::string(s.message()).c_str());
      }
    }
    if (!c.checkpoint_path.empty()) Checkpoint(**table, c.checkpoint_path).IgnoreError();
    next_checkpoint = absl::Now() + period;
  }
  std::fprintf(stderr, "rpl-replay: shutting down\n");
  metrics.reset();
  (*server)->Shutdown();
  (*ingest)->Stop();
  absl::Status result;
  if (!c.durability_dir.empty()) {
    if (absl::Status s = (*ingest)->Snapshot(); !s.ok()) {
      // The log still holds everything since the last snapshot: nothing is lost.
      result = absl::InternalError(absl::StrCat("snapshot failed: ", s.message()));
    }
  }
  (*table)->Close();
  if (!c.checkpoint_path.empty()) {
    if (absl::Status s = Checkpoint(**table, c.checkpoint_path); !s.ok()) {
      return absl::InternalError(absl::StrCat("checkpoint failed: ", s.message()));
    }
  }
  return result;
}

}  // namespace rpl::replay
