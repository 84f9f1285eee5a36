#!/usr/bin/env bash
# Produces the default frozen driving policy pi^D into a folder, from scratch, in one command:
#   deploy/train_driving.sh OUT_DIR [SETS_YAML]
# 1. scenario towns (rdar_scenarios) unless SETS_YAML is given or OUT_DIR/scenarios/sets.yaml exists;
# 2. behaviour-cloning data on the train seeds: SUMO-driven log episodes + noisy-expert episodes,
#    on the towns and (unless CITY=0) on real-city networks (CITY_SETS, recorded with CITY_CONFIG);
# 3. training with random agent masking -> OUT_DIR/pi_d_bc.bin;
# 4. DAGGER_ROUNDS rounds of DAgger (the latest pi^D drives, the expert relabels; fine-tuning on
#    all data so far) -> OUT_DIR/pi_d.bin;
# 5. the closed-loop quality report on the eval seeds -> OUT_DIR/report/report.md.
# Progress is printed by every step. Env: BUILD_DIR (default <repo>/build), CONFIG (default
# configs/driving.yaml), LOG_EPISODES / PERT_EPISODES / DAGGER_EPISODES (per round) / DAGGER_ROUNDS /
# REPORT_EPISODES, SKIP_REPORT=1; CITY=0 (towns only), CITY_SETS (default: OUT_DIR/city_sets.yaml, written
# from the sumo-tools OSM nets A10KW and bs3d and the Bologna 'joined' net when absent; the DRT osm net and
# ingolstadt7 stay held out for evaluation), CITY_CONFIG (default configs/driving_city.yaml: the traffic the
# bare nets lack), CITY_LOG_EPISODES / CITY_PERT_EPISODES / CITY_DAGGER_EPISODES.
# An interrupted run resumes: finished data chunks and models are kept.
# Each data chunk is its own file: a SUMO abort (sumo.md) loses one chunk, never the run.
set -euo pipefail
OUT=${1:?usage: deploy/train_driving.sh OUT_DIR [SETS_YAML]}
REPO=$(cd "$(dirname "$0")/.." && pwd)
BUILD_DIR=${BUILD_DIR:-$REPO/build}
BIN=$BUILD_DIR/bin
CONFIG=${CONFIG:-$REPO/configs/driving.yaml}
LOG_EPISODES=${LOG_EPISODES:-24}
PERT_EPISODES=${PERT_EPISODES:-12}
DAGGER_EPISODES=${DAGGER_EPISODES:-18}
DAGGER_ROUNDS=${DAGGER_ROUNDS:-4}
REPORT_EPISODES=${REPORT_EPISODES:-40}
CHUNK=${CHUNK:-6}
CITY=${CITY:-1}
CITY_CONFIG=${CITY_CONFIG:-$REPO/configs/driving_city.yaml}
CITY_LOG_EPISODES=${CITY_LOG_EPISODES:-18}
CITY_PERT_EPISODES=${CITY_PERT_EPISODES:-12}
CITY_DAGGER_EPISODES=${CITY_DAGGER_EPISODES:-12}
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
if [[ $CITY == 1 ]]; then
  CITY_SETS=${CITY_SETS:-$OUT/city_sets.yaml}
  if [[ ! -f $CITY_SETS ]]; then
    nets=()
    for n in "$SUMO_HOME/tools/game/A10KW/osm.net.xml" "$SUMO_HOME/tools/game/bs3d/bs.net.xml" \
             "$SUMO_HOME/tools/sumolib/scenario/scenarios/RealWorld/joined/joined_buslanes.net.xml"; do
      [[ -f $n ]] && nets+=("$n")
    done
    if (( ${#nets[@]} == 0 )); then
      echo "warning: no real-city net found under $SUMO_HOME/tools (Debian package sumo-tools): training on the towns only" >&2
      CITY=0
    else
      { echo "train:"; for n in "${nets[@]}"; do echo "  - $n"; done; echo "eval: []"; } > "$CITY_SETS"
      echo "   real-city training nets: ${nets[*]} -> $CITY_SETS"
    fi
  fi
fi
record() {  # sets config driver first_seed episodes name [extra args]
  local sets=$1 config=$2 driver=$3 seed=$4 n=$5 name=$6; shift 6
  local i=0
  while (( i < n )); do
    local m=$(( n - i < CHUNK ? n - i : CHUNK ))
    local f="$OUT/data/${name}_$(( seed + i )).rdd"
    if [[ -f $f ]]; then echo "   $f exists, kept"; else
      "$BIN/rdar_drive_record" --config "$config" --sets "$sets" --driver "$driver" --first-seed $(( seed + i )) \
        --episodes $m --out "$f" "$@" || echo "warning: chunk $f failed (lost), continuing" >&2
    fi
    i=$(( i + m ))
  done
}
echo "== [2/5] recording $LOG_EPISODES log + $PERT_EPISODES perturbed episodes on the towns"
record "$SETS" "$CONFIG" log 1000 "$LOG_EPISODES" log
record "$SETS" "$CONFIG" perturbed 2000 "$PERT_EPISODES" pert
if [[ $CITY == 1 ]]; then
  echo "== [2/5] recording $CITY_LOG_EPISODES log + $CITY_PERT_EPISODES perturbed episodes on the real-city nets"
  record "$CITY_SETS" "$CITY_CONFIG" log 1000 "$CITY_LOG_EPISODES" clog
  record "$CITY_SETS" "$CITY_CONFIG" perturbed 2000 "$CITY_PERT_EPISODES" cpert
fi
echo "== [3/5] behaviour cloning with random agent masking"
if [[ -f $OUT/pi_d_bc.bin ]]; then echo "   $OUT/pi_d_bc.bin exists, kept"; else
  shopt -s nullglob
  "$BIN/rdar_drive_train" --config "$CONFIG" --data "$OUT"/data/log_*.rdd "$OUT"/data/pert_*.rdd "$OUT"/data/clog_*.rdd "$OUT"/data/cpert_*.rdd --out "$OUT/pi_d_bc.bin"
  shopt -u nullglob
fi
model=$OUT/pi_d_bc.bin
for (( r = 1; r <= DAGGER_ROUNDS; ++r )); do
  echo "== [4/5] DAgger round $r/$DAGGER_ROUNDS: $DAGGER_EPISODES episodes driven by $(basename "$model"), relabelled by the expert; fine-tune"
  next=$OUT/pi_d_dagger$r.bin
  (( r == DAGGER_ROUNDS )) && next=$OUT/pi_d.bin
  if [[ -f $next ]]; then echo "   $next exists, kept"; else
    record "$SETS" "$CONFIG" policy $(( 3000 + 1000 * r )) "$DAGGER_EPISODES" "dagger$r" --model "$model"
    [[ $CITY == 1 ]] && record "$CITY_SETS" "$CITY_CONFIG" policy $(( 3000 + 1000 * r )) "$CITY_DAGGER_EPISODES" "cdagger$r" --model "$model"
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
