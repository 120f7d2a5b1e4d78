# The vehicle runtime: the DDS writers of the experience stream and the telemetry, and the
# policy client (download / watch, verified).
add_library(rpl_actor_dds experience_writer.cc telemetry_writer.cc)
target_link_libraries(rpl_actor_dds PUBLIC rpl_common absl::status absl::statusor absl::strings
  absl::time PRIVATE rpl_dds_types CycloneDDS::ddsc)

find_package(gRPC CONFIG REQUIRED)

add_library(rpl_policy_client policy_client.cc)
target_link_libraries(rpl_policy_client PUBLIC rpl_policy rpl_proto rpl_sha256 rpl_signing rpl_tls gRPC::grpc++
  absl::time)

# Real servers on 127.0.0.1:0: the learner's PolicyServer and the client against it.
rpl_test(policy_api_test SOURCES policy_api_test.cc
  LIBS rpl_policy_client rpl_policy_service gRPC::grpc++_reflection)

# The actor: a batched group of trucks driving on the published policy (actor.h), and
# rpl-actor, the actor as its own process.
add_library(rpl_actor actor.cc actor_loop.cc actor_config.cc actor_metrics.cc policy_state.cc policy_watcher.cc
  safety_envelope.cc)
target_link_libraries(rpl_actor PUBLIC rpl_actor_dds rpl_policy_client rpl_signing rpl_policy rpl_fleet_observation rpl_fleet_sim
  rpl_metrics rpl_common absl::status absl::statusor absl::strings absl::str_format absl::time)

add_executable(rpl-actor actor_main.cc)
target_link_libraries(rpl-actor PRIVATE rpl_actor)

# Config strictness (the library and rpl-actor's exit codes) and RunActor in-process against a
# replay ingest; the process tests against a PolicyServer are tests/actor_process_test.cc.
rpl_test(actor_test SOURCES actor_test.cc LIBS rpl_actor rpl_replay_dds RUNS rpl-actor)

rpl_test(safety_envelope_test SOURCES safety_envelope_test.cc LIBS rpl_actor)

# The state file of state_dir: round trip, damage, a writer killed mid-way.
rpl_test(policy_state_test SOURCES policy_state_test.cc LIBS rpl_actor)
