#!/usr/bin/env bash
# The full test suite: installs what is missing, builds, runs every test with ctest, the
# README's main command, then the fuzz targets and the sanitizer builds (below).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" -j 2 --output-on-failure --timeout 300
# The README's main command, end to end (short: 20 s of a smaller fleet, then the orderly stop).
bash scripts/run.sh fleet up --config deploy/config/fleet.yaml --actors 1 --vehicles-per-actor 2 \
  --duration 20 --out "${BUILD_DIR:-build}/fleet_smoke" > /dev/null
echo "test: scripts/run.sh works"

# Fuzzing and sanitizers (docs/fuzzing.md), after the suite. One clang ASan+UBSan tree
# (build-asan) serves the fuzz targets and the ASan test subset; TSan has its own (build-tsan).
#   RPL_CI_SANITIZERS=1      runs the three stages (default 0 for now: the clang trees of the
#                            merged tree are not yet verified to build; docs/fuzzing.md)
#   RPL_CI_FUZZ=0, RPL_CI_ASAN=0, RPL_CI_TSAN=0   skip one stage
#   RPL_CI_FUZZ_SECONDS=N    seconds per fuzz target (default 5; two targets run at once)
#   RPL_CI_ASAN_TESTS="..."  the ASan test binaries (default: the CI subset below; "all": the
#                            whole list of scripts/sanitize.sh)
if [ "${RPL_CI_SANITIZERS:-0}" != 0 ]; then
  if [ "${RPL_CI_FUZZ:-1}" != 0 ]; then
    start=$SECONDS
    FUZZ_BUILD_DIR=build-asan bash scripts/fuzz.sh "${RPL_CI_FUZZ_SECONDS:-5}"
    echo "test: fuzz stage took $((SECONDS - start)) s"
  fi
  if [ "${RPL_CI_ASAN:-1}" != 0 ]; then
    start=$SECONDS
    # The CI subset (CI time, docs/fuzzing.md): the decoders' unit suites and the DDS and gRPC
    # service suites; the learner suites run under ASan locally (scripts/sanitize.sh asan).
    asan_tests="${RPL_CI_ASAN_TESTS:-common_test fleet_sim_test policy_test replay_test dds_experience_test replay_service_test policy_api_test}"
    if [ "$asan_tests" = all ]; then asan_tests=""; fi
    BUILD_DIR=build-asan SANITIZE_TESTS="$asan_tests" bash scripts/sanitize.sh asan
    echo "test: asan stage took $((SECONDS - start)) s"
  fi
  if [ "${RPL_CI_TSAN:-1}" != 0 ]; then
    start=$SECONDS
    BUILD_DIR=build-tsan bash scripts/sanitize.sh tsan
    echo "test: tsan stage took $((SECONDS - start)) s"
  fi
fi
