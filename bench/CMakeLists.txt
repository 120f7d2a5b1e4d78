add_library(rpl_bench sim_bench.cc)
target_link_libraries(rpl_bench PUBLIC rpl_fleet_sim benchmark::benchmark)
