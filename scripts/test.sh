#!/usr/bin/env bash
# Runs the whole test suite: the C++ tests (ctest) and the Python tests (pytest).
# Needs scripts/install.sh to have run once.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=$(nproc)
cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release -DDERCOORD_BUILD_PYTHON=OFF > /dev/null
cmake --build build/cpp -j "$jobs"
ctest --test-dir build/cpp --output-on-failure -j "$jobs"
.venv/bin/python -m pytest tests/python -q
