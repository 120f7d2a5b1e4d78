add_library(rpl_bench sim_bench.cc learner_bench.cc)
target_link_libraries(rpl_bench PUBLIC rpl_fleet_sim rpl_learner benchmark::benchmark
  PRIVATE nlohmann_json::nlohmann_json absl::strings)
# The PyTorch reference of `rpl bench learner`: found beside the executable (the build tree gets
# a copy in build/bench/, next to what build/cli/rpl looks for as ../bench/), else in this source
# tree (FindPytorchReference in learner_bench.h).
target_compile_definitions(rpl_bench PRIVATE
  RPL_BENCH_PYTORCH_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/pytorch_mpo_reference.py")
configure_file(pytorch_mpo_reference.py ${CMAKE_CURRENT_BINARY_DIR}/pytorch_mpo_reference.py
  COPYONLY)

# `rpl bench replay`, `rpl bench policy-api` and `rpl bench fleet`: the services' data paths over
# real DDS and gRPC on loopback, with child processes for the publishers, ddsperf, rpl-replay and
# the rpl-actors.
add_library(rpl_service_bench child_process.cc replay_bench.cc policy_api_bench.cc fleet_bench.cc)
target_link_libraries(rpl_service_bench
  PUBLIC nlohmann_json::nlohmann_json absl::status absl::statusor absl::time
  PRIVATE rpl_replay_service rpl_replay_client rpl_actor_dds rpl_policy_service rpl_policy_client
    rpl_metrics rpl_common absl::strings)

rpl_test(bench_test
  SOURCES
    learner_bench_test.cc
  LIBS rpl_bench)

# docs/results.md, "How much there is to gain".
