#!/usr/bin/env bash
# Builds the core, the CLI and the C++ tests with AddressSanitizer + UndefinedBehaviorSanitizer
# into build/asan and runs ctest there (run by .ci/run after scripts/test.sh).
# Ipopt, MUMPS, BLAS and SuiteSparse are Debian's, uninstrumented; see docs/fuzzing.md.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
build=build/asan
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DDERCOORD_BUILD_PYTHON=OFF \
  -DDERCOORD_SANITIZE="address;undefined" > /dev/null
cmake --build "$build" -j "$jobs"
# Any report fails the test that caused it; leaks included.
export ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
supp=scripts/lsan.supp
if [[ -s $supp ]]; then export LSAN_OPTIONS="suppressions=$(pwd)/$supp:print_suppressions=0"; fi
ctest --test-dir "$build" --output-on-failure -j "$jobs"
