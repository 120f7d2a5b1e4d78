add_library(rpl_fleet_sim
  config.cc
  cycle.cc
  delaunay.cc
  engine.cc
  eval.cc
  fleet.cc
  gear_oracle.cc
  gearbox.cc
  preview_dp.cc
  preview_dp_cost.cc
  road.cc
  trace.cc
  vecto_engine.cc
  world.cc
)
target_link_libraries(rpl_fleet_sim PUBLIC rpl_common)

rpl_test(fleet_sim_test
  SOURCES
    config_test.cc
    cycle_test.cc
    engine_test.cc
    fleet_test.cc
    gear_oracle_test.cc
    gearbox_test.cc
    physics_test.cc
    amt_test.cc
    headroom_test.cc
    preview_dp_test.cc
  LIBS rpl_fleet_sim)
