add_library(rpl_bench sim_bench.cc)
target_link_libraries(rpl_bench PUBLIC rpl_fleet_sim benchmark::benchmark)

# docs/results.md, "How much there is to gain".
add_executable(rpl_headroom_probe headroom_probe.cc)
target_link_libraries(rpl_headroom_probe PRIVATE rpl_fleet_sim)
