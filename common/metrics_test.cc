#include "common/metrics.h"

#include "gtest/gtest.h"

namespace rpl {
namespace {

TEST(MetricsServerTest, ServesRegisteredSeriesOnAnEphemeralPort) {
  auto server = MetricsServer::Start("127.0.0.1:0");
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_GT((*server)->port(), 0);
  auto& steps = CounterFamily((*server)->registry(), "rpl_test_steps_total", "Steps.");
  steps.Add({{"vehicle", "a0-v1"}}).Increment(41);
  steps.Add({{"vehicle", "a0-v2"}}).Increment(2);
  GaugeFamily((*server)->registry(), "rpl_test_mpg", "MPG.").Add({{"vehicle", "a0-v1"}}).Set(8.5);

  auto body = HttpGet((*server)->address(), "/metrics");
  ASSERT_TRUE(body.ok()) << body.status();
  std::vector<MetricSample> samples = ParseMetrics(*body);
  EXPECT_EQ(FindMetric(samples, "rpl_test_steps_total", {{"vehicle", "a0-v1"}}), 41.0);
  EXPECT_EQ(FindMetric(samples, "rpl_test_steps_total", {{"vehicle", "a0-v2"}}), 2.0);
  EXPECT_EQ(FindMetric(samples, "rpl_test_mpg", {{"vehicle", "a0-v1"}}), 8.5);
  EXPECT_EQ(FindMetric(samples, "rpl_test_mpg", {{"vehicle", "nope"}}), std::nullopt);
}

TEST(MetricsServerTest, APortInUseIsAnErrorNotACrash) {
  auto first = MetricsServer::Start("127.0.0.1:0");
  ASSERT_TRUE(first.ok()) << first.status();
  auto second = MetricsServer::Start((*first)->address());
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kUnavailable) << second.status();
}

TEST(MetricsServerTest, AnAddressWithoutAPortIsRejected) {
  auto s = MetricsServer::Start("localhost");
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << s.status();
  EXPECT_EQ(MetricsServer::Start("127.0.0.1:99999").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(HttpGetTest, ANonexistentPathAndAClosedPortAreUnavailable) {
  auto server = MetricsServer::Start("127.0.0.1:0");
  ASSERT_TRUE(server.ok());
  EXPECT_EQ(HttpGet((*server)->address(), "/nothing-here").status().code(),
            absl::StatusCode::kUnavailable);
  const std::string address = (*server)->address();
  server->reset();
  EXPECT_EQ(HttpGet(address, "/metrics", absl::Seconds(2)).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST(ParseMetricsTest, ReadsLabelsEscapesAndSpecialValues) {
  const std::string text =
      "# HELP x A help.\n"
      "# TYPE x gauge\n"
      "x{a=\"1\",b=\"q\\\"uote\"} 2.5\n"
      "y 7 1700000000000\n"
      "z{le=\"+Inf\"} +Inf\n"
      "broken{a=\"1\" 3\n"
      "\n";
  std::vector<MetricSample> s = ParseMetrics(text);
  ASSERT_EQ(s.size(), 3u);
  EXPECT_EQ(s[0].labels.at("b"), "q\"uote");
  EXPECT_EQ(FindMetric(s, "x", {{"a", "1"}}), 2.5);
  EXPECT_EQ(FindMetric(s, "y"), 7.0);
  EXPECT_TRUE(std::isinf(*FindMetric(s, "z")));
}

}  // namespace
}  // namespace rpl
