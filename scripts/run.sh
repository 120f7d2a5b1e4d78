#!/usr/bin/env bash
# The main job: installs what is missing, builds, then runs `rpl` with the arguments given.
# With no arguments it runs the baseline evaluation of Table 2 on FTP-75+HUDDS.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
if [ $# -eq 0 ]; then
  set -- eval --policy baseline --cycle ftp75+hudds --runs 25 --noise
fi
exec "${BUILD_DIR:-build}/cli/rpl" "$@"
