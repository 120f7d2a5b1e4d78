#!/usr/bin/env bash
# The full test suite: installs what is missing, builds, runs every test with ctest, the
# README's main command, then the fuzz targets and the sanitizer builds (below).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
bash scripts/setup.sh
echo "test: setup took $((SECONDS - start)) s"
start=$SECONDS
bash scripts/build.sh
echo "test: build took $((SECONDS - start)) s"
start=$SECONDS
ctest --test-dir "${BUILD_DIR:-build}" -j 2 --output-on-failure --timeout 300
# The README's main command, end to end (short: 20 s of a smaller fleet, then the orderly stop).
bash scripts/run.sh fleet up --config deploy/config/fleet.yaml --actors 1 --vehicles-per-actor 2 \
  --duration 20 --out "${BUILD_DIR:-build}/fleet_smoke" > /dev/null
echo "test: suite and scripts/run.sh took $((SECONDS - start)) s"

# Fuzzing and sanitizers (docs/fuzzing.md), after the suite. One clang ASan+UBSan tree
# (build-asan) serves the fuzz targets and the ASan test binaries; TSan has its own (build-tsan).
#   RPL_CI_SANITIZERS=0      skips the three stages (default 1)
#   RPL_CI_FUZZ=0, RPL_CI_ASAN=0, RPL_CI_TSAN=0   skip one stage
#   RPL_CI_FUZZ_SECONDS=N    seconds per fuzz target (default 5; two targets run at once)
#   RPL_CI_FUZZ_SEED=N       libFuzzer seed (default 1: CI explores what a local run with it did)
#   RPL_CI_ASAN_TESTS="..."  the ASan test binaries (default: scripts/sanitize.sh's whole list)
if [ "${RPL_CI_SANITIZERS:-1}" != 0 ]; then
  if [ "${RPL_CI_FUZZ:-1}" != 0 ]; then
    start=$SECONDS
    FUZZ_BUILD_DIR=build-asan FUZZ_SEED="${RPL_CI_FUZZ_SEED:-1}" bash scripts/fuzz.sh "${RPL_CI_FUZZ_SECONDS:-5}"
    echo "test: fuzz stage took $((SECONDS - start)) s"
  fi
  if [ "${RPL_CI_ASAN:-1}" != 0 ]; then
    start=$SECONDS
    BUILD_DIR=build-asan SANITIZE_TESTS="${RPL_CI_ASAN_TESTS:-}" bash scripts/sanitize.sh asan
    echo "test: asan stage took $((SECONDS - start)) s"
  fi
  if [ "${RPL_CI_TSAN:-1}" != 0 ]; then
    start=$SECONDS
    BUILD_DIR=build-tsan bash scripts/sanitize.sh tsan
    echo "test: tsan stage took $((SECONDS - start)) s"
  fi
fi
