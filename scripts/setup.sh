#!/usr/bin/env bash
# Installs the Debian 12 packages that rpl-powertrain builds and tests with.
# Quick (one dpkg query) when everything is already installed.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config ccache
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  cyclonedds-dev cyclonedds-tools prometheus-cpp-dev libeigen3-dev libabsl-dev
  libcli11-dev libspdlog-dev nlohmann-json3-dev libyaml-cpp-dev
  libgtest-dev libgmock-dev libbenchmark-dev libssl-dev
  prometheus  # the server: tests scrape the services with a real one on loopback
  gnuplot-nox  # rpl report draws its figures with it
  docker-compose  # tests/deploy_test.cc validates deploy/docker-compose.yml offline
  chromium  # tests/web_dashboard_test.cc drives rpl fleet up's dashboard in headless Chromium
  iproute2  # tests/fault_partition_test.cc: ip netns, veth links (tests/netns_util.h)
  clang libclang-rt-14-dev  # scripts/fuzz.sh (libFuzzer) and scripts/sanitize.sh (ASan, TSan)
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
# node and npm for the browser test (it installs the npm package playwright-core itself); any
# node >= 18 on PATH will do, e.g. one installed outside apt.
if ! command -v node >/dev/null 2>&1; then missing+=(nodejs); fi
if ! command -v npm >/dev/null 2>&1; then missing+=(npm); fi

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present, and node and npm"
  exit 0
fi

echo "setup: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
