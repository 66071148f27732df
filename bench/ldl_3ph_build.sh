#!/usr/bin/env bash
# Compile bench/ldl_3ph_driver.cpp against build/cpp/libdercoord_core.a (configure and build
# build/cpp first: cmake -S . -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release).
set -euo pipefail
cd "$(dirname "$0")/.."
g++ -O2 -std=c++17 -DHAVE_CSTDDEF -Icpp/include -isystem /usr/include/eigen3 \
  -isystem /usr/include/suitesparse $(pkg-config --cflags ipopt) \
  bench/ldl_3ph_driver.cpp build/cpp/libdercoord_core.a $(pkg-config --libs ipopt) \
  -lklu -lbtf -lumfpack -lcholmod -lcamd -lamd -lcolamd -lccolamd -lldl -lsuitesparseconfig \
  -o build/ldl_3ph
echo build/ldl_3ph
