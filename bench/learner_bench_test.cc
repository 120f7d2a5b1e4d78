#include "bench/learner_bench.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "nlohmann/json.hpp"
#include "policy/dense_kernel.h"

namespace rpl::bench {
namespace {

using ::testing::HasSubstr;

bool PositiveFinite(double v) { return v > 0 && std::isfinite(v); }

LearnerBenchOptions Tiny() {
  LearnerBenchOptions o;
  o.batch_transitions = 60;  // 4 sequences of 16 steps (15 transitions each)
  o.sequence_length = 16;
  o.num_samples = 4;
  o.hidden_sizes = {16, 16, 16};
  o.min_time_s = 0.01;
  o.skip_pytorch = true;
  return o;
}

// A stand-in for the reference: a shell script run by /bin/sh that prints `output`.
std::string FakeReference(const std::string& name, const std::string& output, int exit_code) {
  const std::string path =
      (std::filesystem::path(::testing::TempDir()) / ("learner_bench_" + name + ".sh")).string();
  std::ofstream(path) << "cat <<'END'\n" << output << "\nEND\nexit " << exit_code << "\n";
  return path;
}

TEST(LearnerBenchTest, TinyShapesGiveFigures) {
  auto r = RunLearnerBench(Tiny());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->num_sequences, 4);
  EXPECT_EQ(r->num_states, 64);
  EXPECT_EQ(r->batch_transitions, 60);
  EXPECT_EQ(r->update_critic_samples, 64 * 4);
  EXPECT_EQ(r->estep_critic_samples, 60 * 4);
  EXPECT_TRUE(PositiveFinite(r->updates_per_s));
  EXPECT_TRUE(PositiveFinite(r->ms_per_update));
  EXPECT_TRUE(PositiveFinite(r->estep_critic_forward_ms));
  EXPECT_GE(r->update_iterations, 1);
  EXPECT_GE(r->eigen_threads, 1);
  EXPECT_EQ(r->dense_kernel, policy::DenseKernelAvailable());
  if (r->dense_kernel) {
    EXPECT_TRUE(PositiveFinite(r->eigen_estep_critic_forward_ms));
  } else {
    EXPECT_EQ(r->eigen_estep_critic_forward_ms, 0.0);
  }
  EXPECT_FALSE(r->pytorch_ran);
  EXPECT_EQ(r->pytorch_status, "skipped");
  EXPECT_EQ(r->speedup_vs_pytorch, 0.0);

  auto j = nlohmann::json::parse(LearnerBenchResultToJson(*r));
  EXPECT_EQ(j["benchmark"], "learner");
  EXPECT_GT(j["updates_per_s"].get<double>(), 0);
  EXPECT_GT(j["estep_critic_forward_ms"].get<double>(), 0);
  EXPECT_EQ(j["pytorch_updates_per_s"].get<double>(), 0);
  EXPECT_EQ(j["meets_goal"], false);
  EXPECT_EQ(j["shapes"]["num_sequences"], 4);
  EXPECT_EQ(j["pytorch"]["ran"], false);
  EXPECT_EQ(j["pytorch"]["status"], "skipped");
}

// The real reference, when this machine has torch (else skipped: the Eigen side is covered
// above and the reporting paths below).
TEST(LearnerBenchTest, PytorchReferenceAtTinyShapes) {
  LearnerBenchOptions o = Tiny();
  o.skip_pytorch = false;
  auto r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  if (r->pytorch_status == "no_python" || r->pytorch_status == "no_torch") {
    GTEST_SKIP() << "no PyTorch here: " << r->pytorch_not_run_reason;
  }
  ASSERT_TRUE(r->pytorch_ran) << r->pytorch_status << ": " << r->pytorch_not_run_reason;
  EXPECT_TRUE(PositiveFinite(r->updates_per_s));
  EXPECT_TRUE(PositiveFinite(r->pytorch_updates_per_s));
  EXPECT_TRUE(PositiveFinite(r->pytorch_ms_per_update));
  EXPECT_TRUE(PositiveFinite(r->pytorch_estep_critic_forward_ms));
  EXPECT_TRUE(PositiveFinite(r->speedup_vs_pytorch));
  EXPECT_TRUE(PositiveFinite(r->estep_critic_forward_speedup_vs_pytorch));
  EXPECT_EQ(r->pytorch_threads, 1);
  EXPECT_FALSE(r->torch_version.empty());
  EXPECT_FALSE(r->pytorch_blas.empty());
  // The goal is judged only against an optimised BLAS.
  EXPECT_EQ(r->meets_goal, r->pytorch_blas_optimised && r->speedup_vs_pytorch >= 2.0);
}

TEST(LearnerBenchTest, ReferenceScriptIsFoundBesideTheBinaryOrInTheSourceTree) {
  const std::string script = FindPytorchReference();
  ASSERT_FALSE(script.empty());
  EXPECT_TRUE(std::filesystem::is_regular_file(script)) << script;
  EXPECT_THAT(script, HasSubstr("pytorch_mpo_reference.py"));
}

TEST(LearnerBenchTest, PythonComesFromRplPythonElseTheSystemInterpreter) {
  const char* saved = std::getenv("RPL_PYTHON");
  const std::string keep = saved != nullptr ? saved : "";
  unsetenv("RPL_PYTHON");
  EXPECT_EQ(DefaultPythonInterpreter(), "/usr/bin/python3");
  setenv("RPL_PYTHON", "/opt/py/bin/python3", 1);
  EXPECT_EQ(DefaultPythonInterpreter(), "/opt/py/bin/python3");
  if (saved != nullptr) {
    setenv("RPL_PYTHON", keep.c_str(), 1);
  } else {
    unsetenv("RPL_PYTHON");
  }
}

TEST(LearnerBenchTest, MissingPythonIsReportedNotAnError) {
  LearnerBenchOptions o = Tiny();
  o.skip_pytorch = false;
  o.pytorch_python = "/nonexistent/python3";
  auto r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(PositiveFinite(r->updates_per_s));
  EXPECT_FALSE(r->pytorch_ran);
  EXPECT_EQ(r->pytorch_status, "no_python");
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("not found"));
  EXPECT_EQ(nlohmann::json::parse(LearnerBenchResultToJson(*r))["pytorch"]["status"], "no_python");
}

TEST(LearnerBenchTest, MissingTorchIsReportedNotAnError) {
  LearnerBenchOptions o = Tiny();
  o.skip_pytorch = false;
  o.pytorch_python = "/bin/sh";
  // What the reference prints when `import torch` fails.
  o.pytorch_script =
      FakeReference("no_torch",
                    R"({"error": "cannot import torch with /x/python3: No module named 'torch'", )"
                    R"("missing": "torch"})",
                    2);
  auto r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(PositiveFinite(r->updates_per_s));
  EXPECT_FALSE(r->pytorch_ran);
  EXPECT_EQ(r->pytorch_status, "no_torch");
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("cannot import torch"));
}

TEST(LearnerBenchTest, FailingOrMismatchedReferenceIsReported) {
  LearnerBenchOptions o = Tiny();
  o.skip_pytorch = false;
  o.pytorch_python = "/bin/sh";
  o.pytorch_script = FakeReference("crash", "Traceback (most recent call last): boom", 1);
  auto r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->pytorch_status, "failed");
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("boom"));

  // Figures for other shapes than asked for are not taken.
  o.pytorch_script = FakeReference(
      "other_shapes",
      R"({"updates_per_s": 1.0, "ms_per_update": 1000.0, "estep_critic_forward_ms": 10.0, )"
      R"("estep_critic_samples": 240, "num_sequences": 5, "sequence_length": 16, )"
      R"("num_samples": 4, "threads": 1})",
      0);
  r = RunLearnerBench(o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->pytorch_status, "failed");
  EXPECT_THAT(r->pytorch_not_run_reason, HasSubstr("other shapes"));
  EXPECT_EQ(r->speedup_vs_pytorch, 0.0);
}

TEST(LearnerBenchTest, BadOptionsAreInvalidArgument) {
  LearnerBenchOptions o = Tiny();
  o.num_samples = 0;
  EXPECT_EQ(RunLearnerBench(o).status().code(), absl::StatusCode::kInvalidArgument);
  o = Tiny();
  o.sequence_length = 1;
  EXPECT_EQ(RunLearnerBench(o).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace rpl::bench
