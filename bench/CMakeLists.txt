add_library(rpl_bench sim_bench.cc learner_bench.cc)
target_link_libraries(rpl_bench PUBLIC rpl_fleet_sim rpl_learner benchmark::benchmark
  PRIVATE nlohmann_json::nlohmann_json absl::strings)
# Where RunLearnerBench finds the PyTorch reference unless LearnerBenchOptions says otherwise.
target_compile_definitions(rpl_bench PRIVATE
  RPL_BENCH_PYTORCH_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/pytorch_mpo_reference.py")

rpl_test(bench_test
  SOURCES
    learner_bench_test.cc
  LIBS rpl_bench)

# Stand-alone driver (prints the JSON of RunLearnerBench) until `rpl bench learner` exists.
add_executable(learner_bench learner_bench_main.cc)
target_link_libraries(learner_bench PRIVATE rpl_bench CLI11::CLI11)
