cmake_minimum_required(VERSION 3.25)
project(rpl_powertrain VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(RPL_NATIVE "Tune for the building machine (-march=native); OFF for portable images" ON)
option(RPL_BUILD_TESTS "Build the GoogleTest suites" ON)
# Sanitizer builds (docs/fuzzing.md; scripts/sanitize.sh, scripts/fuzz.sh): "address" (ASan +
# UBSan, every UBSan report fatal) or "thread" (TSan); empty (the default) for none. Both build
# with -O1 -gline-tables-only (gcc: -g1) -fno-omit-frame-pointer: file:line in reports, less
# to compile than -g. C (the generated DDS types) and C++ alike.
set(RPL_SANITIZE "" CACHE STRING "Sanitizers: empty, address (ASan+UBSan) or thread (TSan)")
# The libFuzzer targets of fuzz/ (clang only, with RPL_SANITIZE=address): every library is
# built with coverage instrumentation (-fsanitize=fuzzer-no-link), so the ASan test binaries
# of the same build tree share its compile work.
option(RPL_FUZZ "Build the libFuzzer targets in fuzz/ (clang, RPL_SANITIZE=address)" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Warning-free with these on the project's code (scripts/build.sh fails on a warning in it).
# -Wno-missing-field-initializers: a designated initializer that leaves fields out gives them
# their default member initializers (C++20), the idiom of the options structs; GCC 12 warns
# about it anyway (Clang does not for designated initializers).
add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers)
if(RPL_NATIVE)
  add_compile_options(-march=native)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

if(RPL_FUZZ AND NOT (CMAKE_CXX_COMPILER_ID STREQUAL "Clang" AND RPL_SANITIZE STREQUAL "address"))
  message(FATAL_ERROR "RPL_FUZZ=ON needs clang (CXX=clang++ CC=clang) and RPL_SANITIZE=address")
endif()
if(RPL_SANITIZE STREQUAL "address")
  set(rpl_san_flags -fsanitize=address,undefined -fno-sanitize-recover=undefined)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    # float-divide-by-zero is not in clang's "undefined" group; the models divide by data.
    list(APPEND rpl_san_flags -fsanitize=float-divide-by-zero)
  endif()
  if(RPL_FUZZ)
    list(APPEND rpl_san_flags -fsanitize=fuzzer-no-link)
  endif()
elseif(RPL_SANITIZE STREQUAL "thread")
  set(rpl_san_flags -fsanitize=thread)
elseif(NOT RPL_SANITIZE STREQUAL "")
  message(FATAL_ERROR "RPL_SANITIZE must be empty, address or thread, not '${RPL_SANITIZE}'")
endif()
if(NOT RPL_SANITIZE STREQUAL "")
  if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    set(rpl_san_debug -gline-tables-only)
  else()
    set(rpl_san_debug -g1)
  endif()
  add_compile_options(${rpl_san_flags} -O1 ${rpl_san_debug} -fno-omit-frame-pointer)
  add_link_options(${rpl_san_flags})
  # -O1 after the build type's -O3: the last -O wins; assertions stay on (no NDEBUG).
  set(CMAKE_CXX_FLAGS_RELEASE "")
  set(CMAKE_C_FLAGS_RELEASE "")
endif()

find_package(absl CONFIG REQUIRED)
find_package(yaml-cpp CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)
find_package(benchmark CONFIG REQUIRED)
find_package(CycloneDDS CONFIG REQUIRED)  # CycloneDDS::ddsc, idlc_generate (idlc: cyclonedds-tools)
if(RPL_BUILD_TESTS)
  find_package(GTest CONFIG REQUIRED)
  enable_testing()
  include(GoogleTest)
endif()

# Where the binaries find data/ when RPL_DATA_DIR is not set.
set(RPL_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/data" CACHE PATH "Default data directory")

# rpl_test(NAME SOURCES... LIBS ...): one GoogleTest binary registered with ctest.
function(rpl_test name)
  if(NOT RPL_BUILD_TESTS)
    return()
  endif()
  # LABELS: ctest labels of every test case (e.g. `fault`, for `ctest -L fault`).
  # RUNS: binaries the test starts as processes (rpl, rpl-replay, rpl-learner, rpl-actor): built
  # first, their paths compiled in as RPL_CLI, RPL_REPLAY, RPL_LEARNER, RPL_ACTOR.
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS;RUNS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest_main GTest::gmock)
  foreach(binary ${T_RUNS})
    if(binary STREQUAL "rpl")
      set(macro RPL_CLI)
    else()
      string(REPLACE "rpl-" "RPL_" macro "${binary}")
      string(TOUPPER "${macro}" macro)
    endif()
    add_dependencies(${name} ${binary})
    target_compile_definitions(${name} PRIVATE ${macro}="$<TARGET_FILE:${binary}>")
  endforeach()
  target_compile_definitions(${name} PRIVATE RPL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    RPL_BINARY_DIR="${PROJECT_BINARY_DIR}")
  # Each build tree has its own temp dir (::testing::TempDir()), so that test runs in two
  # checkouts on one machine never share files.
  file(MAKE_DIRECTORY "${PROJECT_BINARY_DIR}/test_tmp")
  set(labels)
  if(T_LABELS)
    set(labels LABELS "${T_LABELS}")
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "RPL_DATA_DIR=${RPL_DATA_DIR}"
               ENVIRONMENT_MODIFICATION "TEST_TMPDIR=set:${PROJECT_BINARY_DIR}/test_tmp"
               ${labels})
endfunction()

add_subdirectory(common)
add_subdirectory(fleet_sim)
add_subdirectory(policy)
add_subdirectory(proto)
add_subdirectory(replay)
add_subdirectory(learner)
add_subdirectory(actor)
add_subdirectory(bench)
add_subdirectory(cli)
add_subdirectory(tests)
if(RPL_FUZZ)
  add_subdirectory(fuzz)
endif()
