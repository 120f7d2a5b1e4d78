# Tests that span components live here; unit tests sit beside their code.
rpl_test(cli_test SOURCES cli_test.cc LIBS rpl_common rpl_learner rpl_policy_client
  nlohmann_json::nlohmann_json)  # rpl_learner: writes a policy file for serve-policy
if(TARGET cli_test)
  add_dependencies(cli_test rpl)
  target_compile_definitions(cli_test PRIVATE RPL_CLI="$<TARGET_FILE:rpl>")
endif()

# The experience stream over real Cyclone DDS on loopback (writer -> ingest -> table).
rpl_test(dds_experience_test SOURCES dds_experience_test.cc LIBS rpl_actor_dds rpl_replay_dds)

# rpl train's publishing: versions while training, served and verified by the vehicle's client.
rpl_test(train_publish_test SOURCES train_publish_test.cc
  LIBS rpl_learner_train rpl_policy_service rpl_policy_client)

# The replay service: ingest + gRPC server + client in-process, and rpl-replay as a process.
rpl_test(replay_service_test SOURCES replay_service_test.cc
  LIBS rpl_actor_dds rpl_replay_service rpl_replay_client)
if(TARGET replay_service_test)
  add_dependencies(replay_service_test rpl-replay)
  target_compile_definitions(replay_service_test PRIVATE RPL_REPLAY="$<TARGET_FILE:rpl-replay>")
endif()

# `rpl bench replay` and `rpl bench policy-api` at tiny sizes (fields and sanity, not speed).
rpl_test(bench_cli_test SOURCES bench_cli_test.cc LIBS nlohmann_json::nlohmann_json)
if(TARGET bench_cli_test)
  add_dependencies(bench_cli_test rpl)
  target_compile_definitions(bench_cli_test PRIVATE RPL_CLI="$<TARGET_FILE:rpl>")
endif()
