add_executable(rpl rpl_main.cc)
target_link_libraries(rpl PRIVATE rpl_fleet_sim rpl_learner_train rpl_bench rpl_service_bench rpl_policy_service
  rpl_policy_client CLI11::CLI11 nlohmann_json::nlohmann_json)
