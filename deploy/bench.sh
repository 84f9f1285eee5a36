#!/usr/bin/env bash
# Builds and runs every benchmark under tests/bench; each prints a table of ratios measured in the
# same run (ours against the bare thing it wraps). Output also goes to build/bench/results.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/setup.sh
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "${BUILD_DIR}" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "${BUILD_DIR}" -j "${JOBS:-$(nproc)}"
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
: > "${BUILD_DIR}/bench/results.txt"
for b in "${BUILD_DIR}"/bench/*; do
  [ -x "$b" ] && [ -f "$b" ] || continue
  echo "=== $(basename "$b")" | tee -a "${BUILD_DIR}/bench/results.txt"
  "$b" 2>&1 | tee -a "${BUILD_DIR}/bench/results.txt"
done
