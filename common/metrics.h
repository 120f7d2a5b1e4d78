// A process's Prometheus endpoint: a prometheus-cpp registry served over HTTP at
// http://HOST:PORT/metrics, plus the small pieces every service needs around it (a plain HTTP
// GET for tests and `rpl fleet`, and a reader of the text exposition format).
//
// Naming follows Prometheus conventions: `rpl_<component>_<what>_<unit>`, counters end in
// `_total`, and per-vehicle series carry a `vehicle` label.
//
// MetricsServer is thread-safe: metrics may be updated from any thread while it serves.
#ifndef RPL_COMMON_METRICS_H_
#define RPL_COMMON_METRICS_H_

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "prometheus/counter.h"
#include "prometheus/family.h"
#include "prometheus/gauge.h"
#include "prometheus/histogram.h"
#include "prometheus/registry.h"

namespace prometheus {
class Exposer;
}

namespace rpl {

class MetricsServer {
 public:
  // Serves a new registry at http://listen_address/metrics ("host:port"; port 0 picks a free
  // port, see port()). InvalidArgument for an address without a port; Unavailable naming the
  // address when it cannot be bound.
  static absl::StatusOr<std::unique_ptr<MetricsServer>> Start(const std::string& listen_address);
  ~MetricsServer();
  MetricsServer(const MetricsServer&) = delete;
  MetricsServer& operator=(const MetricsServer&) = delete;

  prometheus::Registry& registry() { return *registry_; }
  // Serves `collectable` too (kept alive by the server), e.g. metrics read at scrape time.
  void Register(std::shared_ptr<prometheus::Collectable> collectable);
  // The bound port and "host:port" with it.
  int port() const { return port_; }
  const std::string& address() const { return address_; }

 private:
  MetricsServer() = default;
  std::shared_ptr<prometheus::Registry> registry_;
  std::vector<std::shared_ptr<prometheus::Collectable>> collectables_;
  std::unique_ptr<prometheus::Exposer> exposer_;
  int port_ = 0;
  std::string address_;
};

// Shorthands for registering a family in `registry` (name, help) and taking one series of it.
prometheus::Family<prometheus::Counter>& CounterFamily(prometheus::Registry& registry,
                                                       const std::string& name,
                                                       const std::string& help);
prometheus::Family<prometheus::Gauge>& GaugeFamily(prometheus::Registry& registry,
                                                   const std::string& name,
                                                   const std::string& help);
prometheus::Family<prometheus::Histogram>& HistogramFamily(prometheus::Registry& registry,
                                                           const std::string& name,
                                                           const std::string& help);
// Bucket bounds for latencies in seconds: 50 us .. 10 s, roughly x2.5 apart.
const std::vector<double>& LatencyBucketsS();

// GET http://host_port/path over HTTP/1.0; the body of a 200 response. Unavailable when the
// server cannot be reached or answers otherwise; DeadlineExceeded after `timeout`.
absl::StatusOr<std::string> HttpGet(const std::string& host_port, const std::string& path,
                                    absl::Duration timeout = absl::Seconds(5));

// One sample of the text exposition format.
struct MetricSample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0.0;
};
// Parses every sample line of `text` (comments and blank lines skipped; malformed lines too).
std::vector<MetricSample> ParseMetrics(const std::string& text);
// The value of the first sample named `name` whose labels include every entry of `labels`.
std::optional<double> FindMetric(const std::vector<MetricSample>& samples,
                                 const std::string& name,
                                 const std::map<std::string, std::string>& labels = {});

}  // namespace rpl

#endif  // RPL_COMMON_METRICS_H_
