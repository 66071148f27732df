#!/usr/bin/env bash
# Builds the libFuzzer harnesses (clang, ASan + UBSan) into build/fuzz and runs each for
# SECONDS (default 60) from the seed corpus fuzz/corpus. Fails on the first crash, sanitizer
# report, oracle failure, timeout or out-of-memory; the input is saved in build/fuzz/artifacts/.
#   bash scripts/fuzz.sh [SECONDS] [HARNESS...]     (docs/fuzzing.md)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
shift || true
harnesses=("$@")
[[ ${#harnesses[@]} -eq 0 ]] && harnesses=(fuzz_case_reader fuzz_step)
build=build/fuzz
CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DDERCOORD_BUILD_PYTHON=OFF -DDERCOORD_BUILD_TESTS=OFF -DDERCOORD_BUILD_CLI=OFF \
  -DDERCOORD_BUILD_FUZZERS=ON > /dev/null
cmake --build "$build" -j "$(nproc)" --target "${harnesses[@]}"
export ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
mkdir -p "$build/artifacts"
for h in "${harnesses[@]}"; do
  # A scratch corpus: the fuzzer adds to it, the committed seeds stay as they are.
  corpus="$build/corpus-$h"
  mkdir -p "$corpus"
  echo "fuzz.sh: $h for ${seconds}s"
  log="$build/$h.log"
  set +e
  "$build/fuzz/$h" "$corpus" fuzz/corpus -dict=fuzz/case.dict -max_total_time="$seconds" \
    -max_len=16384 -timeout=20 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$build/artifacts/$h-" > "$log" 2>&1
  rc=$?
  set -e
  if [[ $rc -ne 0 ]]; then
    tail -n 80 "$log" >&2
    echo "fuzz.sh: $h failed (exit $rc); the input is in $build/artifacts/, the log in $log" >&2
    exit "$rc"
  fi
  grep -E "^stat::number_of_executed_units|^stat::peak_rss_mb|^#[0-9]+ *DONE" "$log" || true
done
