#!/usr/bin/env bash
# Configures and builds rpl-powertrain into build/ (Release, -march=native by default), and
# fails when the compiler warns about the project's own code (-Wall -Wextra; warnings that
# GCC reports inside its own or the system's headers, e.g. GCC bug 105593 in the AVX-512
# intrinsics, are not the project's and are listed but not fatal). A warning shows again on a
# ccache hit, so an incremental build checks what it rebuilt.
# Environment: BUILD_DIR (default build), RPL_NATIVE (ON|OFF, default ON), JOBS (default 2),
# RPL_ALLOW_WARNINGS=1 (report the project's warnings without failing).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir="${BUILD_DIR:-build}"
if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DRPL_NATIVE="${RPL_NATIVE:-ON}"
fi
log="$build_dir/build.log"
set +e
cmake --build "$build_dir" -j "${JOBS:-2}" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
set -e
[ "$rc" -eq 0 ] || exit "$rc"
# The project's files are named relative to the build directory (../dir/file.cc:line:col).
own=$(grep -E '^\.\./[^:]+:[0-9]+:[0-9]+: warning:' "$log" | sort -u || true)
if [ -n "$own" ]; then
  echo "scripts/build.sh: the compiler warned about the project's code:" >&2
  echo "$own" >&2
  [ "${RPL_ALLOW_WARNINGS:-0}" = 1 ] || exit 1
fi
