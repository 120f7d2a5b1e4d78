#!/usr/bin/env bash
# The full test suite: installs what is missing, builds, runs every test with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" -j 2 --output-on-failure --timeout 300
# The README's main command, end to end (short: 20 s of a smaller fleet, then the orderly stop).
bash scripts/run.sh fleet up --config deploy/config/fleet.yaml --actors 1 --vehicles-per-actor 2 \
  --duration 20 --out "${BUILD_DIR:-build}/fleet_smoke" > /dev/null
echo "test: scripts/run.sh works"
