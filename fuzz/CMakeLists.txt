# libFuzzer targets, one per decoder of outside data (docs/fuzzing.md). Built only with
# -DRPL_FUZZ=ON (clang, RPL_SANITIZE=address; scripts/fuzz.sh configures it). A new target is
# one file NAME_fuzz.cc defining LLVMFuzzerTestOneInput, one rpl_fuzz_target(NAME LIBS ...)
# line here, and a seed corpus in corpus/NAME/ (optionally a dictionary NAME.dict).

# rpl_fuzz_target(NAME LIBS ...): executable fuzz_NAME from NAME_fuzz.cc.
function(rpl_fuzz_target name)
  cmake_parse_arguments(F "" "" "LIBS" ${ARGN})
  add_executable(fuzz_${name} ${name}_fuzz.cc)
  target_link_libraries(fuzz_${name} PRIVATE ${F_LIBS})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(fuzz_${name} PRIVATE RPL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set_property(GLOBAL APPEND PROPERTY RPL_FUZZ_TARGETS fuzz_${name})
endfunction()

rpl_fuzz_target(weights LIBS rpl_policy)
rpl_fuzz_target(policy_version LIBS rpl_policy_client)
rpl_fuzz_target(dds_chunk LIBS rpl_replay_dds rpl_dds_types)
rpl_fuzz_target(replay_requests LIBS rpl_replay_service)
rpl_fuzz_target(policy_requests LIBS rpl_policy_service)
rpl_fuzz_target(sim_config LIBS rpl_fleet_sim)
rpl_fuzz_target(train_config LIBS rpl_learner_train)
rpl_fuzz_target(actor_config LIBS rpl_actor)
rpl_fuzz_target(learner_config LIBS rpl_learner_service)
rpl_fuzz_target(replay_config LIBS rpl_replay_config)
rpl_fuzz_target(cycle_csv LIBS rpl_fleet_sim)
rpl_fuzz_target(engine_map LIBS rpl_fleet_sim)
rpl_fuzz_target(vecto_engine LIBS rpl_fleet_sim)
rpl_fuzz_target(gearbox LIBS rpl_fleet_sim)
rpl_fuzz_target(table_checkpoint LIBS rpl_replay)
rpl_fuzz_target(learner_checkpoint LIBS rpl_learner)
rpl_fuzz_target(policy_state LIBS rpl_actor)

# `cmake --build B --target rpl_fuzz`: every target above.
get_property(rpl_fuzz_all GLOBAL PROPERTY RPL_FUZZ_TARGETS)
add_custom_target(rpl_fuzz DEPENDS ${rpl_fuzz_all})

# rpl_fuzz_seeds OUT_DIR: the binary targets' seed inputs (fuzz/corpus/ is its output).
add_executable(rpl_fuzz_seeds make_seeds.cc)
target_link_libraries(rpl_fuzz_seeds PRIVATE rpl_actor rpl_learner rpl_policy rpl_replay rpl_proto
  rpl_sha256)
