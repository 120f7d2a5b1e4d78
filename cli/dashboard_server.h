// The web dashboard of `rpl fleet up`: a small HTTP/1.0 GET server on a thread of its own
// (plain sockets, one connection at a time, bounded requests), the page it serves at `/` (one
// self-contained HTML file, inline JS and CSS, no external assets) and the JSON of `/api/fleet`
// built from the processes' Prometheus metrics.
#ifndef RPL_CLI_DASHBOARD_SERVER_H_
#define RPL_CLI_DASHBOARD_SERVER_H_

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "common/metrics.h"

namespace rpl::cli {

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

class DashboardServer {
 public:
  // Called on the server's thread with the request's path (query string removed); a 404
  // answer for paths it does not serve.
  using Handler = std::function<HttpResponse(const std::string& path)>;
  // Largest request head read; longer requests get 431 and are closed.
  static constexpr size_t kMaxRequestBytes = 8192;

  // Listens on `listen_address` ("host:port", port 0 picks a free one). InvalidArgument for a
  // malformed address, Unavailable when it cannot be bound.
  static absl::StatusOr<std::unique_ptr<DashboardServer>> Start(const std::string& listen_address,
                                                                Handler handler);
  ~DashboardServer();  // Stop()
  DashboardServer(const DashboardServer&) = delete;
  DashboardServer& operator=(const DashboardServer&) = delete;

  // Stops accepting and joins the thread (idempotent).
  void Stop();
  // "host:port" with the bound port.
  const std::string& address() const { return address_; }

 private:
  DashboardServer() = default;
  void Serve();
  void HandleConnection(int fd);

  int listen_fd_ = -1;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  Handler handler_;
  std::string address_;
};

// One point of the learning curve kept by the fleet.
struct CurvePoint {
  double elapsed_s = 0;
  double mean_eval_mpg = 0;  // NaN before any evaluation drive
  double learner_version = 0;
};

// The JSON of /api/fleet from one scrape of each process: vehicles (vehicle, running_mpg,
// train_mpg, eval_mpg, baseline_mpg, policy_version; null where not reported yet), fleet
// (vehicles, mean running/eval MPG), learner, replay and history.
std::string FleetApiJson(const std::vector<MetricSample>& learner,
                         const std::vector<MetricSample>& replay,
                         const std::vector<std::vector<MetricSample>>& actors,
                         const std::vector<CurvePoint>& history, double elapsed_s);

// The mean last-eval-cycle MPG over the vehicles that have one (NaN when none has).
double MeanEvalMpg(const std::vector<std::vector<MetricSample>>& actors);

// The page served at `/`.
const std::string& DashboardPage();

}  // namespace rpl::cli

#endif  // RPL_CLI_DASHBOARD_SERVER_H_
