#!/usr/bin/env bash
# Builds RDAR and runs the whole default test suite (GoogleTest via CTest).
# Usage: deploy/test.sh [ctest args...]     e.g. deploy/test.sh -R transport
# Env: BUILD_DIR (default build), JOBS (default nproc).
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/setup.sh
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
echo "test: configuring ${BUILD_DIR}"
cmake -S . -B "${BUILD_DIR}" -G Ninja -DCMAKE_BUILD_TYPE=Release -DRDAR_BUILD_TESTS=ON >"${BUILD_DIR}.configure.log" 2>&1 \
  || { tail -n 30 "${BUILD_DIR}.configure.log"; exit 1; }
echo "test: building with ${JOBS} jobs"
cmake --build "${BUILD_DIR}" -j "${JOBS}"
# Stale SHM segments of killed processes from earlier runs would only waste memory.
fastdds shm clean >/dev/null 2>&1 || true
echo "test: running the suite"
cd "${BUILD_DIR}"
ctest --output-on-failure --timeout 900 "$@"
