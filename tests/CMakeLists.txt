# Tests that span components live here; unit tests sit beside their code.
# rpl_learner: the test writes a policy file for serve-policy.
rpl_test(cli_test SOURCES cli_test.cc LIBS rpl_common rpl_learner rpl_policy_client rpl_policy_store
  nlohmann_json::nlohmann_json RUNS rpl)

# The experience stream over real Cyclone DDS on loopback (writer -> ingest -> table).
rpl_test(dds_experience_test SOURCES dds_experience_test.cc LIBS rpl_actor_dds rpl_replay_dds)

# rpl train's publishing: versions while training, served and verified by the vehicle's client.
rpl_test(train_publish_test SOURCES train_publish_test.cc
  LIBS rpl_learner_train rpl_policy_service rpl_policy_client)

# The replay service: ingest + gRPC server + client in-process, and rpl-replay as a process.
rpl_test(replay_service_test SOURCES replay_service_test.cc
  LIBS rpl_actor_dds rpl_replay_service rpl_replay_client
  RUNS rpl-replay)

# rpl-replay's metrics scraped by a real Prometheus server (Debian's prometheus package).
rpl_test(replay_metrics_test SOURCES replay_metrics_test.cc
  LIBS rpl_actor_dds rpl_metrics rpl_replay_client nlohmann_json::nlohmann_json
  RUNS rpl-replay)

# rpl-learner against rpl-replay, both as processes (DDS experience in, verified policies out).
rpl_test(learner_service_test SOURCES learner_service_test.cc
  LIBS rpl_actor_dds rpl_policy_client rpl_replay_client rpl_metrics rpl_policy_store
  RUNS rpl-learner rpl-replay)

# rpl-actor as a process: an in-test PolicyServer and replay ingest, real gRPC and DDS.
rpl_test(actor_process_test SOURCES actor_process_test.cc
  LIBS rpl_policy_service rpl_replay_dds rpl_dds_types rpl_metrics rpl_learner
  RUNS rpl-actor)

# The distributed system as processes: rpl-replay, rpl-learner, two rpl-actor processes of four
# vehicles, a real Prometheus server (versions, per-vehicle accounting, per-vehicle MPG).
rpl_test(fleet_integration_test SOURCES fleet_integration_test.cc
  LIBS rpl_metrics rpl_tls nlohmann_json::nlohmann_json absl::strings
  RUNS rpl-replay rpl-learner rpl-actor)

# rpl fleet up as a user runs it (progress, Ctrl-C stops every process, config errors).
rpl_test(fleet_up_test SOURCES fleet_up_test.cc
  LIBS rpl_metrics nlohmann_json::nlohmann_json absl::strings
  RUNS rpl rpl-replay rpl-learner rpl-actor)

# `rpl bench replay`, `rpl bench policy-api` and `rpl bench fleet` at tiny sizes (fields and
# sanity, not speed).
rpl_test(bench_cli_test SOURCES bench_cli_test.cc LIBS nlohmann_json::nlohmann_json
  RUNS rpl rpl-replay rpl-actor)

# dashboards/rpl-fleet.json: every PromQL query of the Grafana dashboard returns series from a
# real Prometheus scraping a short local fleet (rpl-replay, rpl-learner, two rpl-actor).
rpl_test(dashboard_test SOURCES dashboard_test.cc
  LIBS rpl_policy_client rpl_metrics nlohmann_json::nlohmann_json absl::strings
  RUNS rpl-replay rpl-learner rpl-actor)
if(TARGET dashboard_test)
  target_compile_definitions(dashboard_test PRIVATE
    RPL_DASHBOARD="${PROJECT_SOURCE_DIR}/dashboards/rpl-fleet.json")
endif()

# deploy/: the compose file (validated by docker-compose), the Dockerfile, Prometheus, Grafana
# and the Kubernetes manifests against the built binaries and the configs; `rpl health`.
rpl_test(deploy_test SOURCES deploy_test.cc
  LIBS rpl_common yaml-cpp CycloneDDS::ddsc absl::time
  RUNS rpl rpl-replay rpl-learner rpl-actor)

# rpl fleet up's web dashboard in headless Chromium (playwright-core, installed by the test into
# BUILD/web_test with npm when missing): the figures shown against the actors' /metrics, and a
# screenshot. Needs /usr/bin/chromium and node (scripts/setup.sh).
rpl_test(web_dashboard_test SOURCES web_dashboard_test.cc
  LIBS rpl_metrics nlohmann_json::nlohmann_json absl::strings
  RUNS rpl rpl-replay rpl-learner rpl-actor)

# Transport security: mutual TLS to the PolicyService and the ReplayService with dev-mode
# certificates, refusals (plaintext, another CA, another fleet, a vehicle outside the
# certificate), PEM file errors, and `rpl certs`.
rpl_test(tls_test SOURCES tls_test.cc
  LIBS rpl_policy_client rpl_policy_service rpl_replay_service rpl_replay_client rpl_metrics
  rpl_tls absl::strings nlohmann_json::nlohmann_json
  RUNS rpl rpl-actor)

# Fault injection (label `fault`: `ctest -L fault`). rpl-learner killed with SIGKILL mid-run and
# restarted on its out_dir and port: versions stay monotonic, vehicles keep driving, recovery.
rpl_test(fault_learner_crash_test SOURCES fault_learner_crash_test.cc
  LIBS rpl_metrics rpl_policy_client absl::strings LABELS fault
  RUNS rpl-replay rpl-learner rpl-actor)

# Fault injection: one rpl-actor in a network namespace of its own (tests/netns_util.h), cut
# off for 60 s and healed; per-vehicle accounting of the replay against what it published.
# Needs root and iproute2 (skips otherwise).
rpl_test(fault_partition_test SOURCES fault_partition_test.cc
  LIBS rpl_metrics rpl_tls absl::strings absl::str_format LABELS fault
  RUNS rpl-replay rpl-learner rpl-actor)

# Crash faults as processes: rpl-replay killed with SIGKILL mid-run and restarted on its data
# directory (no transition lost), rpl-learner killed and restarted (versions never reused).
rpl_test(crash_recovery_test SOURCES crash_recovery_test.cc
  LIBS rpl_metrics rpl_tls absl::strings LABELS fault
  RUNS rpl-replay rpl-learner rpl-actor)

# Signed policies and the safety envelope: rpl-actor as a process against an in-test
# PolicyService streaming signed, tampered, replayed and rolled-back versions (real gRPC and DDS).
rpl_test(policy_signing_test SOURCES policy_signing_test.cc
  LIBS rpl_policy_service rpl_replay_dds rpl_dds_types rpl_metrics rpl_learner rpl_signing
  RUNS rpl-actor)

# The actor's non-volatile policy state (state_dir): rpl-actor killed with SIGKILL and restarted
# against a learner that lost its checkpoint, and damaged state files (real gRPC and DDS).
rpl_test(actor_state_test SOURCES actor_state_test.cc
  LIBS rpl_actor rpl_policy_service rpl_replay_dds rpl_dds_types rpl_metrics rpl_learner rpl_signing
  CycloneDDS::ddsc
  RUNS rpl-actor)
