#!/usr/bin/env bash
# The full test suite: installs what is missing, builds, runs every test with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" -j 2 --output-on-failure --timeout 300
# The README's main command, end to end (short: one noise-free run).
bash scripts/run.sh eval --policy baseline --cycle ftp75 --runs 1 --json > /dev/null
echo "test: scripts/run.sh works"
