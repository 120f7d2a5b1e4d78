find_package(Threads REQUIRED)

add_library(rpl_replay
  rate_limiter.cc
  selectors.cc
  sequence.cc
  sequence_adder.cc
  table.cc
)
target_link_libraries(rpl_replay PUBLIC rpl_common absl::status absl::statusor absl::strings
  absl::str_format absl::time Threads::Threads)

rpl_test(replay_test
  SOURCES
    rate_limiter_test.cc
    selectors_test.cc
    sequence_adder_test.cc
    table_test.cc
  LIBS rpl_replay)

# The ingest core (step accounting, holds, the write-ahead log, snapshots, recovery, acks) with
# no DDS in it, and the DDS reader of the experience stream over it (replay service side).
add_library(rpl_replay_ingest ingest_core.cc experience_log.cc)
target_link_libraries(rpl_replay_ingest PUBLIC rpl_replay absl::time)
rpl_test(ingest_core_test SOURCES ingest_core_test.cc LIBS rpl_replay_ingest)
add_library(rpl_replay_dds dds_ingest.cc)
target_link_libraries(rpl_replay_dds PUBLIC rpl_replay_ingest PRIVATE rpl_dds_types CycloneDDS::ddsc)

# The gRPC ReplayService over a table (and the ingest's counters), and its client.
find_package(gRPC CONFIG REQUIRED)
add_library(rpl_replay_service replay_service.cc)
target_link_libraries(rpl_replay_service PUBLIC rpl_replay rpl_replay_dds rpl_proto rpl_tls gRPC::grpc++
  PRIVATE gRPC::grpc++_reflection)
add_library(rpl_replay_client replay_client.cc)
target_link_libraries(rpl_replay_client PUBLIC rpl_common rpl_tls rpl_proto gRPC::grpc++ absl::status
  absl::statusor absl::time)

# Its Prometheus metrics, read from the table and the ingest at scrape time.
add_library(rpl_replay_metrics replay_metrics.cc)
target_link_libraries(rpl_replay_metrics PUBLIC rpl_replay rpl_replay_dds rpl_replay_service rpl_metrics)

# rpl-replay's config (validation and loader) and the process as a library (RunReplay).
add_library(rpl_replay_config replay_config.cc)
target_link_libraries(rpl_replay_config PUBLIC rpl_common rpl_tls PRIVATE rpl_policy)
add_library(rpl_replay_process replay_process.cc)
target_link_libraries(rpl_replay_process PUBLIC rpl_replay_config PRIVATE rpl_replay_service
  rpl_replay_metrics)

# rpl-replay: the replay service as its own process (DDS ingest + table + gRPC server).
add_executable(rpl-replay replay_main.cc)
target_link_libraries(rpl-replay PRIVATE rpl_replay_process absl::strings)

# The durability log (segments, framing, torn tails, corruption, compaction).
rpl_test(experience_log_test SOURCES experience_log_test.cc LIBS rpl_replay_ingest)
rpl_test(replay_config_test SOURCES replay_config_test.cc LIBS rpl_replay_config)
