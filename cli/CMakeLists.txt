# rpl fleet up: the distributed system as processes on this machine.
# Its web dashboard: a small HTTP server, the page and /api/fleet.
add_library(rpl_dashboard_server dashboard_server.cc)
target_link_libraries(rpl_dashboard_server PUBLIC rpl_metrics absl::status absl::strings
  PRIVATE nlohmann_json::nlohmann_json)
find_package(Threads REQUIRED)
target_link_libraries(rpl_dashboard_server PUBLIC Threads::Threads)
rpl_test(dashboard_server_test SOURCES dashboard_server_test.cc
  LIBS rpl_dashboard_server nlohmann_json::nlohmann_json)

add_library(rpl_fleet_launcher fleet.cc fleet_config.cc)
target_link_libraries(rpl_fleet_launcher PUBLIC rpl_common rpl_tls rpl_metrics rpl_signing rpl_dashboard_server
  absl::status absl::strings absl::str_format absl::time yaml-cpp)
rpl_test(fleet_config_test SOURCES fleet_config_test.cc LIBS rpl_fleet_launcher)

# rpl report: Figure 3, Figure 4 and Table 2 from training runs (gnuplot).
add_library(rpl_report report.cc)
target_link_libraries(rpl_report PUBLIC rpl_learner rpl_fleet_sim nlohmann_json::nlohmann_json
  absl::status absl::str_format)

# rpl health: gRPC health and metrics probes for container health checks.
find_package(gRPC CONFIG REQUIRED)
add_library(rpl_health health.cc)
target_link_libraries(rpl_health PUBLIC rpl_common rpl_tls absl::status absl::time PRIVATE gRPC::grpc++
  absl::strings)

add_executable(rpl rpl_main.cc commands.cc eval_commands.cc bench_commands.cc inspect_command.cc
  policy_commands.cc ops_commands.cc)
target_link_libraries(rpl PRIVATE rpl_fleet_sim rpl_learner_train rpl_bench rpl_service_bench
  rpl_policy_service rpl_policy_client rpl_fleet_launcher rpl_report rpl_health CLI11::CLI11
  nlohmann_json::nlohmann_json)
