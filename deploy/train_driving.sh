#!/usr/bin/env bash
# Produces the default frozen driving policy pi^D into a folder, from scratch, in one command:
#   deploy/train_driving.sh OUT_DIR [SETS_YAML]
# 1. scenario towns (rdar_scenarios) unless SETS_YAML is given or OUT_DIR/scenarios/sets.yaml exists;
# 2. behaviour-cloning data on the train seeds: SUMO-driven log episodes + noisy-expert episodes;
# 3. training with random agent masking -> OUT_DIR/pi_d_bc.bin;
# 4. DAGGER_ROUNDS rounds of DAgger (the latest pi^D drives, the expert relabels; fine-tuning on
#    all data so far) -> OUT_DIR/pi_d.bin;
# 5. the closed-loop quality report on the eval seeds -> OUT_DIR/report/report.md.
# Progress is printed by every step. Env: BUILD_DIR (default <repo>/build), CONFIG (default
# configs/driving.yaml), LOG_EPISODES / PERT_EPISODES / DAGGER_EPISODES (per round) / DAGGER_ROUNDS /
# REPORT_EPISODES, SKIP_REPORT=1. An interrupted run resumes: finished data chunks and models are kept.
# Each data chunk is its own file: a SUMO abort (sumo.md) loses one chunk, never the run.
set -euo pipefail
OUT=${1:?usage: deploy/train_driving.sh OUT_DIR [SETS_YAML]}
REPO=$(cd "$(dirname "$0")/.." && pwd)
BUILD_DIR=${BUILD_DIR:-$REPO/build}
BIN=$BUILD_DIR/bin
CONFIG=${CONFIG:-$REPO/configs/driving.yaml}
LOG_EPISODES=${LOG_EPISODES:-24}
PERT_EPISODES=${PERT_EPISODES:-12}
DAGGER_EPISODES=${DAGGER_EPISODES:-12}
DAGGER_ROUNDS=${DAGGER_ROUNDS:-4}
REPORT_EPISODES=${REPORT_EPISODES:-40}
CHUNK=${CHUNK:-6}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
for b in rdar_scenarios rdar_drive_record rdar_drive_train rdar_drive_report; do
  [[ -x $BIN/$b ]] || { echo "error: $BIN/$b missing: cmake --build $BUILD_DIR --target $b" >&2; exit 1; }
done
mkdir -p "$OUT/data"
SETS=${2:-$OUT/scenarios/sets.yaml}
if [[ ! -f $SETS ]]; then
  echo "== [1/5] generating scenario towns into $OUT/scenarios"
  "$BIN/rdar_scenarios" --out "$OUT/scenarios" --train 6 --eval 4 --eval-seeds 15 --seed 3
fi
record() {  # driver first_seed episodes name [extra args]
  local driver=$1 seed=$2 n=$3 name=$4; shift 4
  local i=0
  while (( i < n )); do
    local m=$(( n - i < CHUNK ? n - i : CHUNK ))
    local f="$OUT/data/${name}_$(( seed + i )).rdd"
    if [[ -f $f ]]; then echo "   $f exists, kept"; else
      "$BIN/rdar_drive_record" --config "$CONFIG" --sets "$SETS" --driver "$driver" --first-seed $(( seed + i )) \
        --episodes $m --out "$f" "$@" || echo "warning: chunk $f failed (lost), continuing" >&2
    fi
    i=$(( i + m ))
  done
}
echo "== [2/5] recording $LOG_EPISODES log + $PERT_EPISODES perturbed episodes"
record log 1000 "$LOG_EPISODES" log
record perturbed 2000 "$PERT_EPISODES" pert
echo "== [3/5] behaviour cloning with random agent masking"
if [[ -f $OUT/pi_d_bc.bin ]]; then echo "   $OUT/pi_d_bc.bin exists, kept"; else
  "$BIN/rdar_drive_train" --config "$CONFIG" --data "$OUT"/data/log_*.rdd "$OUT"/data/pert_*.rdd --out "$OUT/pi_d_bc.bin"
fi
model=$OUT/pi_d_bc.bin
for (( r = 1; r <= DAGGER_ROUNDS; ++r )); do
  echo "== [4/5] DAgger round $r/$DAGGER_ROUNDS: $DAGGER_EPISODES episodes driven by $(basename "$model"), relabelled by the expert; fine-tune"
  next=$OUT/pi_d_dagger$r.bin
  (( r == DAGGER_ROUNDS )) && next=$OUT/pi_d.bin
  if [[ -f $next ]]; then echo "   $next exists, kept"; else
    record policy $(( 3000 + 1000 * r )) "$DAGGER_EPISODES" "dagger$r" --model "$model"
    "$BIN/rdar_drive_train" --config "$CONFIG" --data "$OUT"/data/*.rdd --init "$model" --epochs 3 --out "$next"
  fi
  model=$next
done
(( DAGGER_ROUNDS > 0 )) || cp "$model" "$OUT/pi_d.bin"
if [[ ${SKIP_REPORT:-0} != 1 ]]; then
  echo "== [5/5] closed-loop quality report on the eval seeds"
  "$BIN/rdar_drive_report" --config "$CONFIG" --sets "$SETS" --model "$OUT/pi_d.bin" --max-episodes "$REPORT_EPISODES" --out "$OUT/report"
fi
echo "default pi^D: $OUT/pi_d.bin  (load with rdar::driving::LoadDrivingPolicy)"
