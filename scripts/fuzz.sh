#!/usr/bin/env bash
# Builds the libFuzzer targets of fuzz/ with clang (-fsanitize=fuzzer,address,undefined, every
# UBSan report fatal) and runs each for a bounded time from its seed corpus (docs/fuzzing.md).
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET ...]     (default 30 s; TARGET e.g. weights)
# Environment: FUZZ_BUILD_DIR (default build-fuzz), FUZZ_JOBS (targets run at once, default 2),
# FUZZ_RSS_MB (default 2048), FUZZ_TIMEOUT_S (one input, default 10), JOBS (build, default 2),
# FUZZ_SKIP_BUILD=1 (run the targets as built), FUZZ_SEED (libFuzzer's -seed; unset: a new one
# each run). With a seed a run explores the same inputs in the same order, so a CI run that stops
# sooner than a local one with the same seed finds nothing the local one did not.
# Fails when any target reports a crash, leak, timeout, out-of-memory or UBSan error; its
# input is kept under FUZZ_BUILD_DIR/fuzz_out/TARGET/ and the command that replays it printed.
# The corpus each run grows is FUZZ_BUILD_DIR/fuzz_out/TARGET/corpus (the committed seeds in
# fuzz/corpus/ are only read).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-30}"
shift || true
build_dir="${FUZZ_BUILD_DIR:-build-fuzz}"
root="$(pwd)"

if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DRPL_SANITIZE=address -DRPL_FUZZ=ON -DRPL_NATIVE="${RPL_NATIVE:-ON}" > /dev/null
fi
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  for f in fuzz/*_fuzz.cc; do
    n="${f#fuzz/}"
    targets+=("${n%_fuzz.cc}")
  done
fi
if [ "${FUZZ_SKIP_BUILD:-0}" != 1 ]; then
  cmake --build "$build_dir" -j "${JOBS:-2}" --target $(printf 'fuzz_%s ' "${targets[@]}")
fi

out="$root/$build_dir/fuzz_out"
mkdir -p "$out"
# One target: fuzz_out/NAME/{corpus/,log,crash-*|leak-*|timeout-*|oom-*}. Exit status: the
# fuzzer's (0 when nothing was found in the time given).
run_one() {
  local name=$1 dir="$out/$1"
  rm -rf "$dir" && mkdir -p "$dir/corpus"
  local args=(-max_total_time="$seconds" -rss_limit_mb="${FUZZ_RSS_MB:-2048}"
    -timeout="${FUZZ_TIMEOUT_S:-10}" -print_final_stats=1 -artifact_prefix="$dir/")
  [ -n "${FUZZ_SEED:-}" ] && args+=(-seed="$FUZZ_SEED")
  [ -f "fuzz/$name.dict" ] && args+=(-dict="$root/fuzz/$name.dict")
  local seeds=()
  [ -d "fuzz/corpus/$name" ] && seeds=("$root/fuzz/corpus/$name")
  # TMPDIR: the targets' scratch files (fuzz_util.h ScratchDir), removed afterwards.
  local tmp="$dir/tmp"
  mkdir -p "$tmp"
  local rc=0
  (cd "$dir" && TMPDIR="$tmp" \
    ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:${ASAN_OPTIONS:-}" \
    UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:${UBSAN_OPTIONS:-}" \
    "$root/$build_dir/fuzz/fuzz_$name" "${args[@]}" "$dir/corpus" "${seeds[@]}" \
    > "$dir/log" 2>&1) || rc=$?
  rm -rf "$tmp"
  local execs
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$dir/log" | tail -1)
  if [ $rc -eq 0 ]; then
    echo "fuzz: $name ok (${execs:-?} inputs in ${seconds} s, corpus $(ls "$dir/corpus" | wc -l))"
  else
    echo "fuzz: $name FAILED (exit $rc); the end of $dir/log:"
    grep -v '^#\|^INFO\|^MERGE\|^Done' "$dir/log" | tail -40
    for a in "$dir"/crash-* "$dir"/leak-* "$dir"/timeout-* "$dir"/oom-* "$dir"/slow-unit-*; do
      [ -e "$a" ] || continue
      echo "fuzz: reproduce: $build_dir/fuzz/fuzz_$name $a"
    done
  fi
  return $rc
}
export -f run_one
export out seconds root build_dir

status=0
printf '%s\n' "${targets[@]}" | xargs -P "${FUZZ_JOBS:-2}" -I{} bash -c 'run_one {}' || status=1
if [ $status -ne 0 ]; then
  echo "fuzz: FAILED (see above)" >&2
  exit 1
fi
echo "fuzz: ${#targets[@]} targets ran ${seconds} s each, nothing found"
