#!/usr/bin/env bash
# Closed-loop evaluation of the trained RDAR models (configs/models, see its README) against every
# baseline (closest-k, random-k, attribution, path scorer, no filter) on the held-out towns: rdar_eval with configs/eval.yaml (Table 1 at
# k = 10, metrics against k, complexity against N, scene pictures) into OUT/report. Resumable:
# run it again after a kill and finished episodes are kept. Extra arguments go to rdar_eval
# (e.g. --workers 4, --report-only, --scenario my.sumocfg --seeds 50 for a city of your own).
#   deploy/evaluate.sh [OUT (default runs/eval)] [rdar_eval options…]
# Env: BUILD_DIR (build), JOBS (nproc), RDAR_EVAL_CONFIG (configs/eval.yaml).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=runs/eval
if [[ $# -gt 0 && $1 != -* ]]; then OUT=$1; shift; fi
CONFIG=${RDAR_EVAL_CONFIG:-configs/eval.yaml}
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
deploy/setup.sh
cmake -S . -B "${BUILD_DIR}" -G Ninja -DCMAKE_BUILD_TYPE=Release >"${BUILD_DIR}.configure.log" 2>&1 \
  || { tail -n 30 "${BUILD_DIR}.configure.log"; exit 1; }
cmake --build "${BUILD_DIR}" -j "${JOBS}" --target rdar_eval rdar_scenarios
SETS=$(python3 -c "import yaml,sys; print((yaml.safe_load(open(sys.argv[1])) or {}).get('eval',{}).get('scenario_sets',''))" "$CONFIG")
if [[ -n $SETS && ! -f $SETS && $* != *--scenario* ]]; then
  # A fresh clone: the towns deploy/train_rdar.sh trains and evaluates on (the same generator
  # arguments, deterministic), so the committed models in configs/models are evaluated as trained.
  TOWNS=${RDAR_TOWNS:-"--train 8 --eval 20 --eval-seeds 125 --seed 3"}
  echo "evaluate: generating the towns into $(dirname "$SETS") (rdar_scenarios $TOWNS, once)"
  # shellcheck disable=SC2086
  "${BUILD_DIR}/bin/rdar_scenarios" --out "$(dirname "$SETS")" $TOWNS --config configs/sim.yaml
fi
exec "${BUILD_DIR}/bin/rdar_eval" --config "$CONFIG" --out "$OUT" "$@"
