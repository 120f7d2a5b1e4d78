#!/usr/bin/env bash
# Configures and builds rpl-powertrain into build/ (Release, -march=native by default).
# Environment: BUILD_DIR (default build), RPL_NATIVE (ON|OFF, default ON), JOBS (default 2).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir="${BUILD_DIR:-build}"
if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DRPL_NATIVE="${RPL_NATIVE:-ON}"
fi
cmake --build "$build_dir" -j "${JOBS:-2}"
