// The replay service's Prometheus metrics, read from the table and the DDS ingest at scrape time
// (so they never drift from GetInfo): a prometheus::Collectable to register on the process's
// MetricsServer.
//
//   rpl_replay_size_sequences, rpl_replay_max_size_sequences        gauges
//   rpl_replay_inserts_total, rpl_replay_samples_total, rpl_replay_evictions_total (sequences)
//   rpl_replay_waiting_samplers, rpl_replay_waiting_inserters       gauges (rate limiter)
//   rpl_replay_chunks_received_total, rpl_replay_chunks_accepted_total
//   rpl_replay_rejects_total{reason}                                 rejected chunks by reason
//   rpl_replay_steps_accepted_total, rpl_replay_missing_steps_total, rpl_replay_duplicate_steps_total
//   rpl_replay_insert_failures_total, rpl_replay_vehicles
//   rpl_replay_vehicle_steps_accepted_total{vehicle}, rpl_replay_vehicle_missing_steps_total{vehicle},
//   rpl_replay_vehicle_duplicate_steps_total{vehicle}
//   rpl_replay_grpc_requests_total{method,code}    ReplayService calls (malformed: INVALID_ARGUMENT)
//
// Thread-safe (Collect runs on the metrics server's threads).
#ifndef RPL_REPLAY_REPLAY_METRICS_H_
#define RPL_REPLAY_REPLAY_METRICS_H_

#include <vector>

#include "prometheus/collectable.h"
#include "prometheus/metric_family.h"
#include "replay/dds_ingest.h"
#include "replay/replay_service.h"
#include "replay/table.h"

namespace rpl::replay {

class ReplayMetrics : public prometheus::Collectable {
 public:
  // `table` is required; `ingest` may be null (no ingest series). Both must outlive the
  // collector's registration.
  ReplayMetrics(const Table* table, const ExperienceIngest* ingest,
                const ReplayServiceImpl* service = nullptr)
      : table_(table), ingest_(ingest), service_(service) {}
  std::vector<prometheus::MetricFamily> Collect() const override;

 private:
  const Table* const table_;
  const ExperienceIngest* const ingest_;
  const ReplayServiceImpl* const service_;  // may be null
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_REPLAY_METRICS_H_
