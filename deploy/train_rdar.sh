#!/usr/bin/env bash
# Trains RDAR (full-scene scorer) for SECONDS (default 3600) with configs/train.yaml: the main job's
# deploy/run.sh (learner, param server, one actor with two sim_workers, the monitor visible) on 8
# generated training towns; the towns — and 20 held-out evaluation towns × 125 seeds for
# deploy/evaluate.sh — are generated once into runs/train/scenarios. Weights: runs/train/weights.
# A second call continues from the learner's checkpoint. Env as deploy/run.sh (BUILD_DIR, JOBS).
#   deploy/train_rdar.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-3600}
[[ $SECS =~ ^[0-9]+$ ]] || { echo "usage: deploy/train_rdar.sh [SECONDS]  (got '$SECS')" >&2; exit 2; }
RDAR_CONFIG=configs/train.yaml RDAR_RUN_SECONDS=$SECS \
  RDAR_TOWNS=${RDAR_TOWNS:-"--train 8 --eval 20 --eval-seeds 125 --seed 3"} exec deploy/run.sh
