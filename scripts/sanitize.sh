#!/usr/bin/env bash
# The test suite under a sanitizer (tests/README.md "Sanitizer builds", docs/fuzzing.md):
#   scripts/sanitize.sh asan   ASan + UBSan (every report fatal), clang, into build-asan
#   scripts/sanitize.sh tsan   TSan, clang, into build-tsan
# Each builds only the libraries, the test binaries of its list below and the service binaries
# those tests start (-O1 -g -fno-omit-frame-pointer), then runs their tests with ctest, minus
# the exclusions below. The asan build tree is configured as scripts/fuzz.sh configures its
# own (RPL_FUZZ=ON), so that one tree can serve both (FUZZ_BUILD_DIR=build-asan).
# Environment: BUILD_DIR (default build-asan / build-tsan), JOBS (build, default 2),
# CTEST_JOBS (default 2), SANITIZE_TESTS (test binaries to build instead of the list below).
set -euo pipefail
cd "$(dirname "$0")/.."
kind="${1:-}"
root="$(pwd)"

# ASan + UBSan: the unit suites of every library and the suites that drive the decoders and
# services over real DDS, gRPC and processes. Left out: the learning, bench, dashboard, deploy
# and fleet-up suites (tests/README.md says why).
asan_tests=(common_test metrics_test fleet_sim_test policy_test replay_test learner_math_test
  learner_test learner_core_test policy_store_test learner_service_config_test policy_api_test
  dds_experience_test replay_service_test actor_test train_publish_test learner_train_test
  signing_test policy_state_test safety_envelope_test actor_state_test policy_signing_test
  ingest_core_test)
# ctest -E: tests of those binaries that run too long under ASan for CI (tests/README.md).
asan_exclude='NOT_BUILT|MpoLearnerTest\.LearnsTheSameOptimumThroughBootstrappedMultiStepReturns'

# TSan: the suites that exercise concurrency: the table and rate limiter, DDS ingest, the
# replay service (in-process and rpl-replay), the policy service's watch streams, the actor.
tsan_tests=(replay_test dds_experience_test replay_service_test policy_api_test actor_test)
# ReplayBinaryTest.ServesCheckpointsOnSigtermAndRestores: under TSan rpl-replay, once a client
# has sampled it, does not exit within the test's 5 s of SIGTERM; DdsExperienceTest.
# StopsPromptlyAndTwice: a < 2 s timing bound that TSan's slowdown exceeds (tests/README.md).
tsan_exclude='NOT_BUILT|ReplayBinaryTest\.ServesCheckpointsOnSigtermAndRestores|DdsExperienceTest\.StopsPromptlyAndTwice'

case "$kind" in
  asan)
    build_dir="${BUILD_DIR:-build-asan}"
    tests=("${asan_tests[@]}")
    exclude="$asan_exclude"
    config=(-DRPL_SANITIZE=address -DRPL_FUZZ=ON)
    # Leaks: only those of project code fail a test; see tests/lsan.supp.
    export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:${ASAN_OPTIONS:-}"
    export LSAN_OPTIONS="suppressions=$root/tests/lsan.supp:print_suppressions=0:${LSAN_OPTIONS:-}"
    export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:${UBSAN_OPTIONS:-}"
    ;;
  tsan)
    build_dir="${BUILD_DIR:-build-tsan}"
    tests=("${tsan_tests[@]}")
    exclude="$tsan_exclude"
    config=(-DRPL_SANITIZE=thread)
    export TSAN_OPTIONS="suppressions=$root/tests/tsan.supp:halt_on_error=1:second_deadlock_stack=1:${TSAN_OPTIONS:-}"
    ;;
  *)
    echo "usage: $0 asan|tsan" >&2
    exit 2
    ;;
esac
if [ -n "${SANITIZE_TESTS:-}" ]; then read -r -a tests <<< "$SANITIZE_TESTS"; fi

if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DRPL_NATIVE="${RPL_NATIVE:-ON}" "${config[@]}" > /dev/null
fi
# A test binary's add_dependencies bring the service binaries it starts.
cmake --build "$build_dir" -j "${JOBS:-2}" --target "${tests[@]}"
# Binaries left unbuilt register one "NAME_NOT_BUILT" test each: -E drops them.
ctest --test-dir "$build_dir" -j "${CTEST_JOBS:-2}" --output-on-failure --timeout 600 \
  -E "$exclude"
echo "sanitize: $kind: ${#tests[@]} test binaries passed"
