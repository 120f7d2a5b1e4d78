#include "bench/learner_bench.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "nlohmann/json.hpp"

namespace rpl::bench {
namespace {

using ::testing::HasSubstr;

LearnerBenchOptions Tiny() {
  LearnerBenchOptions o;
  o.batch_transitions = 64;
  o.sequence_length = 16;
  o.num_samples = 4;
  o.hidden_sizes = {16, 16, 16};
  o.min_time_s = 0.01;
  o.skip_pytorch = true;
  return o;
}

TEST(LearnerBenchTest, TinyShapesGiveFigures) {
  auto r = RunLearnerBench(Tiny());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->num_sequences, 4);
  EXPECT_EQ(r->batch_transitions, 64);
  EXPECT_EQ(r->critic_samples, 64 * 4);
  EXPECT_GT(r->updates_per_s, 0);
  EXPECT_GT(r->ms_per_update, 0);
  EXPECT_GT(r->critic_forward_ms, 0);
  EXPECT_GE(r->eigen_threads, 1);
  EXPECT_FALSE(r->pytorch_ran);
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("skip"));
  EXPECT_EQ(r->speedup_vs_pytorch, 0.0);

  auto j = nlohmann::json::parse(LearnerBenchResultToJson(*r));
  EXPECT_EQ(j["benchmark"], "learner");
  EXPECT_GT(j["eigen"]["updates_per_s"].get<double>(), 0);
  EXPECT_EQ(j["pytorch"]["ran"], false);
}

TEST(LearnerBenchTest, MissingPythonIsReportedNotAnError) {
  LearnerBenchOptions o = Tiny();
  o.skip_pytorch = false;
  o.pytorch_python = "/nonexistent/python3";
  auto r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GT(r->updates_per_s, 0);
  EXPECT_FALSE(r->pytorch_ran);
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("not found"));
}

TEST(LearnerBenchTest, BadOptionsAreInvalidArgument) {
  LearnerBenchOptions o = Tiny();
  o.num_samples = 0;
  EXPECT_EQ(RunLearnerBench(o).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rpl::bench
