#!/usr/bin/env bash
# Builds the libFuzzer harnesses (tests/fuzz: ASan + UBSan, clang-14) in their own build tree and
# runs each for SECONDS, one after the other (one fuzzer process at a time), starting from the
# seed and regression corpus in tests/fuzz/corpus. Prints a table (executions, exec/s, corpus,
# crashes) and exits 1 if any harness found a crash (its input is kept under BUILD/artifacts).
# Usage: deploy/fuzz.sh [--build-dir DIR] [--only NAME[,NAME]] [--seeds] [--keep-corpus] SECONDS
#   --build-dir   fuzz build tree (default build-fuzz; CMake RDAR_FUZZ=ON, only the fuzz targets)
#   --only        run only these harnesses (comma-separated names, e.g. fuzz_trajectory)
#   --seeds       regenerate tests/fuzz/corpus/*/ seeds with make_seeds (after a format change)
#   --keep-corpus keep what the fuzzers add in BUILD/corpus/<harness> across runs (default: fresh)
# Env: JOBS (build jobs, default 2), RDAR_FUZZ_RSS_MB (per-process memory limit, default 2048).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BUILD=build-fuzz ONLY="" SEEDS=0 KEEP=0 SECONDS_EACH=""
while [ $# -gt 0 ]; do
  case "$1" in
    --build-dir) BUILD=$2; shift 2 ;;
    --only) ONLY=$2; shift 2 ;;
    --seeds) SEEDS=1; shift ;;
    --keep-corpus) KEEP=1; shift ;;
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) SECONDS_EACH=$1; shift ;;
  esac
done
[[ "$SECONDS_EACH" =~ ^[0-9]+$ ]] && [ "$SECONDS_EACH" -ge 1 ] || { echo "fuzz: SECONDS (>= 1) per harness is required (--help)" >&2; exit 2; }
command -v clang++-14 >/dev/null || { echo "fuzz: clang++-14 is missing: run deploy/setup.sh" >&2; exit 2; }
JOBS=${JOBS:-2}
RSS=${RDAR_FUZZ_RSS_MB:-2048}
LAUNCHER=()
command -v ccache >/dev/null && LAUNCHER=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
if [ ! -f "$BUILD/build.ninja" ]; then
  cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DRDAR_FUZZ=ON -DRDAR_BUILD_TESTS=OFF -DRDAR_WITH_SUMO=OFF \
    -DCMAKE_CXX_COMPILER=clang++-14 "${LAUNCHER[@]}" >"$BUILD.configure.log" 2>&1 || { tail -n 30 "$BUILD.configure.log"; exit 1; }
fi
t0=$(date +%s)
cmake --build "$BUILD" --target rdar_fuzzers -j "$JOBS" >"$BUILD.build.log" 2>&1 || { tail -n 40 "$BUILD.build.log"; exit 1; }
echo "fuzz: built the harnesses in $(( $(date +%s) - t0 )) s ($BUILD)"
ALL=$(ls "$BUILD/fuzz" | grep '^fuzz_' | sort)
if [ "$SEEDS" = 1 ]; then
  "$BUILD/fuzz/make_seeds" "$ROOT/tests/fuzz/corpus"
fi
HARNESSES=$ALL
[ -n "$ONLY" ] && HARNESSES=$(tr ',' '\n' <<<"$ONLY")
# Scratch files of the harnesses on tmpfs, removed at the end (also after a crash).
SCRATCH=$(mktemp -d /dev/shm/rdar-fuzz.XXXXXX)
trap 'rm -rf "$SCRATCH"' EXIT
mkdir -p "$BUILD/artifacts" "$BUILD/logs"
printf "%-26s %8s %12s %10s %8s %8s\n" HARNESS SECONDS EXECUTIONS EXEC/S CORPUS CRASHES
total=0 crashed=0
for h in $HARNESSES; do
  [ -x "$BUILD/fuzz/$h" ] || { echo "fuzz: no harness '$h' (have: $(echo $ALL))" >&2; exit 2; }
  seeds="$ROOT/tests/fuzz/corpus/$h"
  work="$BUILD/corpus/$h"
  [ "$KEEP" = 1 ] || rm -rf "$work"
  mkdir -p "$work" "$seeds"
  log="$BUILD/logs/$h.log"
  set +e
  RDAR_FUZZ_SCRATCH=$SCRATCH RDAR_LOG_LEVEL=off "$BUILD/fuzz/$h" -max_total_time="$SECONDS_EACH" -rss_limit_mb="$RSS" \
    -malloc_limit_mb="$RSS" -timeout=20 -print_final_stats=1 -artifact_prefix="$BUILD/artifacts/$h-" \
    "$work" "$seeds" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -n1)
  execs=${execs:-0}
  n=$(ls "$work" | wc -l)
  crash=0
  if [ $rc -ne 0 ]; then
    crash=1 crashed=1
  fi
  total=$((total + execs))
  printf "%-26s %8s %12s %10s %8s %8s\n" "$h" "$SECONDS_EACH" "$execs" "$((execs / SECONDS_EACH))" "$n" "$crash"
  if [ $crash = 1 ]; then
    echo "fuzz: $h exited $rc; its log ($log) ends with:"
    grep -E 'ERROR|SUMMARY|Test unit written|runtime error|abort' "$log" | head -n 12 | sed 's/^/    /'
  fi
done
printf "%-26s %8s %12s\n" TOTAL "" "$total"
exit $crashed
