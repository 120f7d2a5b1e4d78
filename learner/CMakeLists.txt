find_package(Eigen3 3.4 CONFIG REQUIRED)

add_library(rpl_learner_math
  mpo_math.cc
  retrace.cc
)
target_link_libraries(rpl_learner_math PUBLIC rpl_common Eigen3::Eigen absl::status
  absl::statusor absl::strings)
# RPL_OPENMP (policy/CMakeLists.txt, OFF by default): Eigen's threads. PUBLIC, and rpl_learner
# gets it from here and from rpl_policy.
if(RPL_OPENMP)
  find_package(OpenMP REQUIRED)
  target_link_libraries(rpl_learner_math PUBLIC OpenMP::OpenMP_CXX)
endif()
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 false "may be used uninitialized" inside its AVX-512 intrinsics with -march=native
  # (GCC bug 105593); see policy/CMakeLists.txt.
  target_compile_options(rpl_learner_math PUBLIC -Wno-maybe-uninitialized)
endif()

# Training code over the shared networks (policy/): Adam and the M-step's loss. The vehicles
# link rpl_policy alone.
add_library(rpl_learner_optim
  adam.cc
  mstep_loss.cc
)
target_link_libraries(rpl_learner_optim PUBLIC rpl_policy absl::status absl::statusor
  absl::strings absl::span)

rpl_test(learner_math_test
  SOURCES
    adam_test.cc
    mpo_math_test.cc
    mstep_loss_test.cc
    retrace_test.cc
  LIBS rpl_learner_math rpl_learner_optim)

# The learner proper: MPO with a Retrace critic, agent evaluation, the training loop.
add_library(rpl_learner
  agent_eval.cc
  mpo_checkpoint.cc
  mpo_learner.cc
)
target_link_libraries(rpl_learner PUBLIC rpl_learner_math rpl_learner_optim rpl_policy rpl_fleet_observation rpl_fleet_sim rpl_replay)

rpl_test(learner_test
  SOURCES
    mpo_learner_test.cc
  LIBS rpl_learner)

# What rpl train and rpl-learner share: the learner, the residual gate, publishing.
add_library(rpl_learner_core learner_core.cc)
target_link_libraries(rpl_learner_core PUBLIC rpl_learner rpl_policy_store)
rpl_test(learner_core_test SOURCES learner_core_test.cc LIBS rpl_learner_core)

# rpl train: the protocol loop over the in-process replay table.
add_library(rpl_learner_train train.cc train_config.cc)
target_link_libraries(rpl_learner_train PUBLIC rpl_learner_core rpl_learner rpl_replay
  rpl_policy_store)

rpl_test(learner_train_test SOURCES train_test.cc LIBS rpl_learner_train)

# Learning on the truck (20 training cycles, about a minute).
rpl_test(learner_learning_test SOURCES learning_test.cc LIBS rpl_learner_train)

# The store of published policy versions, and the gRPC PolicyService over it.
add_library(rpl_policy_store policy_store.cc)
target_link_libraries(rpl_policy_store PUBLIC rpl_learner rpl_sha256 rpl_signing absl::time)

find_package(gRPC CONFIG REQUIRED)
add_library(rpl_policy_service policy_service.cc)
target_link_libraries(rpl_policy_service PUBLIC rpl_policy_store rpl_proto rpl_metrics rpl_tls gRPC::grpc++
  PRIVATE gRPC::grpc++_reflection)

# rpl-learner: the learner service as its own process (replay samples -> updates -> policies).
add_library(rpl_learner_service learner_service.cc)
target_link_libraries(rpl_learner_service PUBLIC rpl_learner_core rpl_learner_train
  rpl_policy_service rpl_replay_client rpl_metrics absl::time)
add_executable(rpl-learner learner_main.cc)
target_link_libraries(rpl-learner PRIVATE rpl_learner_service)
rpl_test(learner_service_config_test SOURCES learner_service_config_test.cc
  LIBS rpl_learner_service)

rpl_test(policy_store_test SOURCES policy_store_test.cc LIBS rpl_policy_store)
