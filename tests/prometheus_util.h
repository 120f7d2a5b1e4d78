// A real Prometheus server (Debian's /usr/bin/prometheus, installed by scripts/setup.sh) for
// tests: started on a free 127.0.0.1 port with its own config and storage in a test directory,
// scraping the given targets every second, stopped (SIGTERM, then SIGKILL) with the object.
#ifndef RPL_TESTS_PROMETHEUS_UTIL_H_
#define RPL_TESTS_PROMETHEUS_UTIL_H_

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "common/metrics.h"
#include "nlohmann/json.hpp"
#include "tests/process_util.h"

namespace rpl::testing_prometheus {

inline constexpr char kPrometheusBinary[] = "/usr/bin/prometheus";

// A port that was free a moment ago (bound to 127.0.0.1:0 and released): Prometheus cannot
// report the port it bound, so it is given one.
inline int FreePort() {
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof a;
  int port = -1;
  if (bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  close(fd);
  return port;
}

inline std::string UrlEncode(const std::string& s) {
  std::string out;
  char buf[4];
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
      out += static_cast<char>(c);
    } else {
      std::snprintf(buf, sizeof buf, "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

class PrometheusServer {
 public:
  // targets: (job name, "host:port") pairs. Null (with a test failure recorded) when the
  // server does not become ready within 30 s.
  static std::unique_ptr<PrometheusServer> Start(
      const std::vector<std::pair<std::string, std::string>>& targets,
      const std::filesystem::path& dir) {
    std::filesystem::create_directories(dir / "tsdb");
    std::ofstream cfg(dir / "prometheus.yml");
    cfg << "global:\n  scrape_interval: 1s\n  scrape_timeout: 900ms\nscrape_configs:\n";
    for (const auto& [job, target] : targets) {
      cfg << "  - job_name: '" << job << "'\n    static_configs:\n      - targets: ['" << target
          << "']\n";
    }
    cfg.close();
    auto server = std::unique_ptr<PrometheusServer>(new PrometheusServer);
    server->stderr_path_ = (dir / "prometheus.log").string();
    for (int attempt = 0; attempt < 3; ++attempt) {
      const int port = FreePort();
      server->address_ = absl::StrCat("127.0.0.1:", port);
      server->child_ = std::make_unique<testing_process::Child>();
      server->child_->Spawn({kPrometheusBinary, "--config.file=" + (dir / "prometheus.yml").string(),
                             "--storage.tsdb.path=" + (dir / "tsdb").string(),
                             "--web.listen-address=" + server->address_,
                             "--storage.tsdb.retention.time=1h"},
                            server->stderr_path_);
      const absl::Time deadline = absl::Now() + absl::Seconds(30);
      while (absl::Now() < deadline) {
        if (HttpGet(server->address_, "/-/ready", absl::Seconds(1)).ok()) return server;
        if (!server->child_->Running()) break;  // exited (e.g. the port was taken): try another
        absl::SleepFor(absl::Milliseconds(100));
      }
    }
    ADD_FAILURE() << "prometheus did not start: " << testing_process::ReadFile(server->stderr_path_);
    return nullptr;
  }

  ~PrometheusServer() {
    if (child_ && child_->Running()) {
      child_->Signal(SIGTERM);
      child_->Wait(absl::Seconds(10));
    }
  }

  const std::string& address() const { return address_; }

  // An instant query: the "data.result" array of the response.
  absl::StatusOr<nlohmann::json> Query(const std::string& promql) {
    absl::StatusOr<std::string> body =
        HttpGet(address_, "/api/v1/query?query=" + UrlEncode(promql));
    if (!body.ok()) return body.status();
    nlohmann::json j = nlohmann::json::parse(*body, nullptr, false);
    if (j.is_discarded() || j.value("status", "") != "success") {
      return absl::InternalError(absl::StrCat("query '", promql, "': ", *body));
    }
    return j["data"]["result"];
  }

  // Queries until the result has at least `min_series` series (or the timeout); the last result.
  nlohmann::json WaitForSeries(const std::string& promql, size_t min_series,
                               absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    nlohmann::json last = nlohmann::json::array();
    while (absl::Now() < deadline) {
      auto r = Query(promql);
      if (r.ok()) {
        last = *r;
        if (last.size() >= min_series) break;
      }
      absl::SleepFor(absl::Milliseconds(250));
    }
    return last;
  }

  // The value of a series of a query result.
  static double Value(const nlohmann::json& series) {
    return std::stod(series["value"][1].get<std::string>());
  }

 private:
  PrometheusServer() = default;
  std::unique_ptr<testing_process::Child> child_;
  std::string address_;
  std::string stderr_path_;
};

}  // namespace rpl::testing_prometheus

#endif  // RPL_TESTS_PROMETHEUS_UTIL_H_
