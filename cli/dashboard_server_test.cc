// The dashboard's HTTP server: GET /, GET /api/fleet (JSON shape from metric samples), 404,
// malformed, non-GET and oversized requests answered with an error and the server still
// serving, a client that connects and says nothing, and a clean stop.
#include "cli/dashboard_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <string>

#include "absl/strings/numbers.h"
#include "common/metrics.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

// Sends `request` raw to `address` and returns everything the server answers.
std::string RawRequest(const std::string& address, const std::string& request) {
  const int port = std::stoi(address.substr(address.rfind(':') + 1));
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return "";
  }
  timeval tv{5, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  size_t off = 0;
  while (off < request.size()) {
    const ssize_t n = send(fd, request.data() + off, request.size() - off, MSG_NOSIGNAL);
    if (n <= 0) break;  // the server may close early on an oversized request
    off += n;
  }
  std::string out;
  char buf[4096];
  ssize_t n;
  while ((n = recv(fd, buf, sizeof buf, 0)) > 0) out.append(buf, n);
  close(fd);
  return out;
}

std::vector<MetricSample> Samples(const std::string& text) { return ParseMetrics(text); }

class DashboardServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto s = DashboardServer::Start("127.0.0.1:0", [](const std::string& path) {
      if (path == "/") return HttpResponse{200, "text/html; charset=utf-8", DashboardPage()};
      if (path == "/api/fleet") {
        return HttpResponse{200, "application/json",
                            FleetApiJson({}, {}, {}, {{1.0, NAN, 0}, {3.0, 20.5, 2}}, 3.5)};
      }
      return HttpResponse{404, "text/plain", "not found\n"};
    });
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = std::move(*s);
  }
  std::unique_ptr<DashboardServer> server_;
};

TEST_F(DashboardServerTest, ServesThePageAndTheApi) {
  ASSERT_NE(server_->address().rfind("127.0.0.1:", 0), std::string::npos);
  int port = 0;
  ASSERT_TRUE(absl::SimpleAtoi(server_->address().substr(10), &port));
  EXPECT_GT(port, 0);
  auto page = HttpGet(server_->address(), "/");
  ASSERT_TRUE(page.ok()) << page.status();
  EXPECT_NE(page->find("<!DOCTYPE html>"), std::string::npos);
  EXPECT_NE(page->find("/api/fleet"), std::string::npos);
  // Self-contained: no external scripts, styles or fonts.
  EXPECT_EQ(page->find("http://"), std::string::npos);
  EXPECT_EQ(page->find("https://"), std::string::npos);
  EXPECT_EQ(page->find("<script src"), std::string::npos);

  auto api = HttpGet(server_->address(), "/api/fleet?x=1");
  ASSERT_TRUE(api.ok()) << api.status();
  auto j = nlohmann::json::parse(*api);
  EXPECT_TRUE(j["vehicles"].is_array());
  ASSERT_EQ(j["history"].size(), 2u);
  EXPECT_TRUE(j["history"][0]["mean_eval_mpg"].is_null());
  EXPECT_DOUBLE_EQ(j["history"][1]["mean_eval_mpg"].get<double>(), 20.5);
  EXPECT_DOUBLE_EQ(j["elapsed_s"].get<double>(), 3.5);

  const std::string raw = RawRequest(server_->address(), "GET /api/fleet HTTP/1.0\r\n\r\n");
  EXPECT_EQ(raw.rfind("HTTP/1.0 200 OK\r\n", 0), 0u) << raw;
  EXPECT_NE(raw.find("Content-Type: application/json"), std::string::npos) << raw;
}

TEST_F(DashboardServerTest, OtherPathsAre404AndBadRequestsAreRejected) {
  EXPECT_FALSE(HttpGet(server_->address(), "/nothing").ok());
  EXPECT_EQ(RawRequest(server_->address(), "GET /nothing HTTP/1.0\r\n\r\n").rfind("HTTP/1.0 404", 0),
            0u);
  EXPECT_EQ(RawRequest(server_->address(), "garbage\r\n\r\n").rfind("HTTP/1.0 400", 0), 0u);
  EXPECT_EQ(RawRequest(server_->address(), "GET nopath HTTP/1.0\r\n\r\n").rfind("HTTP/1.0 400", 0),
            0u);
  EXPECT_EQ(RawRequest(server_->address(), "POST / HTTP/1.0\r\n\r\n").rfind("HTTP/1.0 405", 0),
            0u);
  // A request head larger than the bound: 431, without reading it all.
  const std::string huge =
      "GET / HTTP/1.0\r\nX-Filler: " + std::string(4 * DashboardServer::kMaxRequestBytes, 'x');
  EXPECT_EQ(RawRequest(server_->address(), huge).rfind("HTTP/1.0 431", 0), 0u);
  // A client that connects and sends nothing is dropped after the request timeout; one that
  // closes at once is ignored.
  EXPECT_EQ(RawRequest(server_->address(), ""), "");
  EXPECT_EQ(RawRequest(server_->address(), "GET / HTT"), "");
  // Still serving.
  EXPECT_TRUE(HttpGet(server_->address(), "/").ok());
}

TEST_F(DashboardServerTest, StopsCleanly) {
  const std::string address = server_->address();
  ASSERT_TRUE(HttpGet(address, "/").ok());
  server_->Stop();
  server_->Stop();  // idempotent
  EXPECT_FALSE(HttpGet(address, "/", absl::Seconds(1)).ok());
  server_.reset();
}

TEST(DashboardServer, RejectsBadAddresses) {
  auto handler = [](const std::string&) { return HttpResponse{}; };
  EXPECT_EQ(DashboardServer::Start("127.0.0.1", handler).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DashboardServer::Start("nohost:80", handler).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto first = DashboardServer::Start("127.0.0.1:0", handler);
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(DashboardServer::Start((*first)->address(), handler).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST(FleetApiJson, VehiclesLearnerReplayAndFleetFromMetrics) {
  const auto actor = Samples(
      "rpl_vehicle_policy_version{vehicle=\"a0-v0\"} 3\n"
      "rpl_vehicle_running_mpg{vehicle=\"a0-v0\"} 21.25\n"
      "rpl_vehicle_baseline_mpg{vehicle=\"a0-v0\"} 20\n"
      "rpl_vehicle_cycle_mpg{vehicle=\"a0-v0\",kind=\"train\"} 21\n"
      "rpl_vehicle_cycle_mpg{vehicle=\"a0-v0\",kind=\"eval\"} 22\n"
      "rpl_vehicle_policy_version{vehicle=\"a0-v1\"} 2\n"
      "rpl_vehicle_running_mpg{vehicle=\"a0-v1\"} 0\n"
      "rpl_vehicle_baseline_mpg{vehicle=\"a0-v1\"} 19\n");
  const auto learner = Samples(
      "rpl_learner_updates_total 120\nrpl_learner_policy_version 4\n"
      "rpl_learner_critic_loss 0.5\nrpl_learner_residual_active 1\n");
  const auto replay = Samples(
      "rpl_replay_size_sequences 10\nrpl_replay_steps_accepted_total 1000\n"
      "rpl_replay_rejects_total{reason=\"a\"} 2\nrpl_replay_rejects_total{reason=\"b\"} 3\n");
  const auto j = nlohmann::json::parse(FleetApiJson(learner, replay, {actor}, {}, 9));
  ASSERT_EQ(j["vehicles"].size(), 2u);
  const auto& v0 = j["vehicles"][0];
  EXPECT_EQ(v0["vehicle"], "a0-v0");
  EXPECT_DOUBLE_EQ(v0["running_mpg"].get<double>(), 21.25);
  EXPECT_DOUBLE_EQ(v0["train_mpg"].get<double>(), 21);
  EXPECT_DOUBLE_EQ(v0["eval_mpg"].get<double>(), 22);
  EXPECT_DOUBLE_EQ(v0["baseline_mpg"].get<double>(), 20);
  EXPECT_DOUBLE_EQ(v0["policy_version"].get<double>(), 3);
  const auto& v1 = j["vehicles"][1];
  EXPECT_TRUE(v1["running_mpg"].is_null());  // nothing driven yet
  EXPECT_TRUE(v1["eval_mpg"].is_null());
  EXPECT_EQ(j["fleet"]["vehicles"], 2);
  EXPECT_DOUBLE_EQ(j["fleet"]["mean_running_mpg"].get<double>(), 21.25);
  EXPECT_DOUBLE_EQ(j["fleet"]["mean_eval_mpg"].get<double>(), 22);
  EXPECT_DOUBLE_EQ(j["learner"]["updates"].get<double>(), 120);
  EXPECT_DOUBLE_EQ(j["learner"]["version"].get<double>(), 4);
  EXPECT_DOUBLE_EQ(j["learner"]["critic_loss"].get<double>(), 0.5);
  EXPECT_EQ(j["learner"]["residual_active"], true);
  EXPECT_DOUBLE_EQ(j["replay"]["size"].get<double>(), 10);
  EXPECT_DOUBLE_EQ(j["replay"]["steps_accepted"].get<double>(), 1000);
  EXPECT_DOUBLE_EQ(j["replay"]["rejects"].get<double>(), 5);
  EXPECT_DOUBLE_EQ(MeanEvalMpg({actor}), 22);
  // Processes not reachable: nulls, not errors.
  const auto empty = nlohmann::json::parse(FleetApiJson({}, {}, {}, {}, 0));
  EXPECT_TRUE(empty["learner"]["version"].is_null());
  EXPECT_TRUE(empty["replay"]["rejects"].is_null());
  EXPECT_TRUE(std::isnan(MeanEvalMpg({})));
}

}  // namespace
}  // namespace rpl::cli
