#include "replay/replay_metrics.h"

#include <string>
#include <utility>

namespace rpl::replay {
namespace {

using prometheus::ClientMetric;
using prometheus::MetricFamily;
using prometheus::MetricType;

ClientMetric Value(MetricType type, double v, std::vector<ClientMetric::Label> labels = {}) {
  ClientMetric m;
  m.label = std::move(labels);
  if (type == MetricType::Counter) {
    m.counter.value = v;
  } else {
    m.gauge.value = v;
  }
  return m;
}

MetricFamily One(const char* name, const char* help, MetricType type, double v) {
  return MetricFamily{name, help, type, {Value(type, v)}};
}

}  // namespace

std::vector<MetricFamily> ReplayMetrics::Collect() const {
  const TableInfo t = table_->Info();
  const MetricType C = MetricType::Counter, G = MetricType::Gauge;
  std::vector<MetricFamily> out = {
      One("rpl_replay_size_sequences", "Sequences held in the replay table.", G, t.size),
      One("rpl_replay_max_size_sequences", "Most sequences the table holds.", G, t.max_size),
      One("rpl_replay_inserts_total", "Sequences inserted (restored checkpoints included).", C,
          t.inserts),
      One("rpl_replay_samples_total", "Sequences handed out by sampling.", C, t.samples),
      One("rpl_replay_evictions_total", "Sequences evicted to make room.", C, t.evictions),
      One("rpl_replay_waiting_samplers", "Sample calls blocked by the rate limiter.", G,
          t.waiting_samplers),
      One("rpl_replay_waiting_inserters", "Inserts blocked by the rate limiter.", G,
          t.waiting_inserters),
  };
  if (service_ != nullptr) {
    MetricFamily requests{"rpl_replay_grpc_requests_total",
                          "ReplayService calls finished, by method and gRPC status code.", C, {}};
    for (const auto& r : service_->request_counts()) {
      requests.metric.push_back(Value(C, r.calls, {{"method", r.method}, {"code", r.code}}));
    }
    out.push_back(std::move(requests));
  }
  if (ingest_ == nullptr) return out;
  const IngestCounters c = ingest_->counters();
  out.push_back(One("rpl_replay_chunks_received_total", "Experience chunks taken from DDS.", C,
                    c.chunks_received));
  out.push_back(One("rpl_replay_chunks_accepted_total",
                    "Chunks that contributed at least one step.", C, c.chunks_accepted));
  MetricFamily rejects{"rpl_replay_rejects_total", "Chunks rejected by validation, by reason.", C,
                       {}};
  for (int r = 0; r < kNumRejectReasons; ++r) {
    rejects.metric.push_back(Value(C, c.rejected_by_reason[r],
                                   {{"reason", RejectReasonName(static_cast<RejectReason>(r))}}));
  }
  out.push_back(std::move(rejects));
  out.push_back(One("rpl_replay_steps_accepted_total", "Steps turned into replay rows.", C,
                    c.steps_accepted));
  out.push_back(One("rpl_replay_missing_steps_total", "Steps skipped by per-vehicle gaps.", C,
                    c.missing_steps));
  out.push_back(One("rpl_replay_duplicate_steps_total", "Steps dropped as already taken.", C,
                    c.duplicate_steps));
  out.push_back(One("rpl_replay_insert_failures_total", "Sequences the table refused.", C,
                    c.insert_failures));
  out.push_back(One("rpl_replay_vehicles", "Distinct vehicles seen.", G, c.vehicles));
  out.push_back(One("rpl_replay_held_chunks",
                    "Out-of-order chunks held waiting for the steps before them.", G,
                    c.held_chunks));
  out.push_back(One("rpl_replay_acks_published_total",
                    "ExperienceAck samples published (durable step per vehicle).", C,
                    c.acks_published));
  out.push_back(One("rpl_replay_log_bytes", "Bytes in the durability log's segment files.", G,
                    c.log_bytes));
  out.push_back(One("rpl_replay_log_records_total",
                    "Accepted chunks appended to the durability log since start.", C,
                    c.log_records));
  out.push_back(One("rpl_replay_log_errors_total",
                    "Durability log appends or fsyncs that failed (steps left unacknowledged).",
                    C, c.log_errors));
  out.push_back(One("rpl_replay_snapshots_total", "Snapshots written since start.", C,
                    c.snapshots));
  out.push_back(One("rpl_replay_recovery_seconds",
                    "Time the start-up recovery took (snapshot state + log replay).", G,
                    c.recovery_seconds));
  out.push_back(One("rpl_replay_recovered_steps",
                    "Transitions (steps) replayed from the durability log at start-up.", G,
                    c.recovered_steps));
  out.push_back(One("rpl_replay_recovered_chunks",
                    "Log records replayed at start-up.", G, c.recovered_chunks));
  out.push_back(One("rpl_replay_log_torn_tail_bytes",
                    "Bytes of a torn last record cut from the log at start-up.", G,
                    c.torn_tail_bytes));
  MetricFamily steps{"rpl_replay_vehicle_steps_accepted_total", "Steps accepted, per vehicle.", C,
                     {}};
  MetricFamily missing{"rpl_replay_vehicle_missing_steps_total",
                       "Steps skipped by gaps, per vehicle.", C, {}};
  MetricFamily dups{"rpl_replay_vehicle_duplicate_steps_total",
                    "Steps dropped as duplicates, per vehicle.", C, {}};
  for (const auto& [id, v] : ingest_->vehicle_counters()) {
    steps.metric.push_back(Value(C, v.steps_accepted, {{"vehicle", id}}));
    missing.metric.push_back(Value(C, v.missing_steps, {{"vehicle", id}}));
    dups.metric.push_back(Value(C, v.duplicate_steps, {{"vehicle", id}}));
  }
  out.push_back(std::move(steps));
  out.push_back(std::move(missing));
  out.push_back(std::move(dups));
  return out;
}

}  // namespace rpl::replay
