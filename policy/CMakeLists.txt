find_package(Eigen3 3.4 CONFIG REQUIRED)

add_library(rpl_policy
  agent_policy.cc
  controller.cc
  dense_kernel.cc
  hybrid_policy.cc
  mlp.cc
  weights.cc
)
target_link_libraries(rpl_policy PUBLIC rpl_common Eigen3::Eigen absl::status absl::statusor
  absl::strings absl::str_format absl::span)
# Eigen runs its matrix products on several threads (Eigen::setNbThreads) only when built with
# OpenMP. OFF by default: with OpenMP every Eigen product uses all cores unless told otherwise,
# which oversubscribes the machine when tests, actors or the simulator run beside the learner;
# the paper's settings and `rpl bench learner` use one thread.
# PUBLIC: Eigen is header-only, so every user must compile with the same flag.
option(RPL_OPENMP "Build Eigen users (rpl_policy, rpl_learner) with OpenMP threads" OFF)
if(RPL_OPENMP)
  find_package(OpenMP REQUIRED)
  target_link_libraries(rpl_policy PUBLIC OpenMP::OpenMP_CXX)
endif()
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 reports false "may be used uninitialized" inside its own AVX-512 intrinsics headers
  # when Eigen is built with -march=native (GCC bug 105593). PUBLIC: users instantiate Eigen too.
  target_compile_options(rpl_policy PUBLIC -Wno-maybe-uninitialized)
endif()

rpl_test(policy_test
  SOURCES
    agent_policy_test.cc
    controller_test.cc
    dense_kernel_test.cc
    hybrid_policy_test.cc
    mlp_test.cc
    weights_test.cc
  LIBS rpl_policy)

# The state of a simulated truck (fleet_sim::Fleet) as the agents see it.
add_library(rpl_fleet_observation fleet_observation.cc)
target_link_libraries(rpl_fleet_observation PUBLIC rpl_policy rpl_fleet_sim)
rpl_test(fleet_observation_test SOURCES fleet_observation_test.cc LIBS rpl_fleet_observation)
