#!/usr/bin/env bash
# Installs everything dercoord needs on Debian 12 (run as root or with sudo), builds and
# installs the package into ./.venv, and — unless --no-run is given — runs the default job.
set -euo pipefail
cd "$(dirname "$0")/.."
run_default=1
[[ "${1:-}" == "--no-run" ]] && run_default=0

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
# --no-install-recommends: libsuitesparse-dev would otherwise pull a 172 MiB GraphBLAS.
$SUDO apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
  build-essential cmake ninja-build pkg-config git \
  libeigen3-dev coinor-libipopt-dev libsuitesparse-dev nlohmann-json3-dev libgtest-dev \
  python3 python3-dev python3-venv python3-pip \
  clang libclang-rt-14-dev > /dev/null

if [[ ! -x .venv/bin/python ]]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements-dev.txt
.venv/bin/python -m pip install -q --no-build-isolation .
echo "dercoord installed in $(pwd)/.venv (activate with: source .venv/bin/activate)"

if [[ $run_default -eq 1 ]]; then
  .venv/bin/dercoord simulate
fi
