#!/usr/bin/env bash
# The main job: installs what is missing, builds, then runs `rpl` with the arguments given.
# With no arguments it runs the fleet simulation (rpl fleet up with deploy/config/fleet.yaml).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
if [ $# -eq 0 ]; then
  set -- fleet up --config deploy/config/fleet.yaml --actors 2 --vehicles-per-actor 4
fi
exec "${BUILD_DIR:-build}/cli/rpl" "$@"
