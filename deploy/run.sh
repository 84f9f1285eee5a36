#!/usr/bin/env bash
# The main job: a short local training run of RDAR on generated towns with the monitor visible.
# Env: RDAR_CONFIG (default configs/quick.yaml), RDAR_RUN_SECONDS (default 240), BUILD_DIR (build),
#      JOBS (nproc), RDAR_TOWNS (rdar_scenarios arguments for the run's towns, generated once into
#      <run_dir>/scenarios; default "--train 3 --eval 2 --eval-seeds 2").
#      A second run continues training from the learner's checkpoint in the run dir.
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/setup.sh
CONFIG=${RDAR_CONFIG:-configs/quick.yaml}
SECS=${RDAR_RUN_SECONDS:-240}
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
RUN=$(python3 -c "import yaml,sys; print((yaml.safe_load(open(sys.argv[1])) or {}).get('experiment',{}).get('run_dir','runs/default'))" "$CONFIG")

echo "run: building the services in ${BUILD_DIR}"
cmake -S . -B "${BUILD_DIR}" -G Ninja -DCMAKE_BUILD_TYPE=Release >"${BUILD_DIR}.configure.log" 2>&1 \
  || { tail -n 30 "${BUILD_DIR}.configure.log"; exit 1; }
cmake --build "${BUILD_DIR}" -j "${JOBS}" --target param_server learner actor sim_worker evaluator monitor rdar_scenarios

if [ ! -f "${RUN}/scenarios/sets.yaml" ]; then
  echo "run: generating towns into ${RUN}/scenarios (once)"
  # shellcheck disable=SC2086
  "${BUILD_DIR}/bin/rdar_scenarios" --out "${RUN}/scenarios" ${RDAR_TOWNS:---train 3 --eval 2 --eval-seeds 2} --config configs/sim.yaml
fi

mkdir -p "${RUN}/results"
deploy/rdar stop --run-dir "${RUN}" >/dev/null 2>&1 || true
deploy/rdar start "${CONFIG}"
trap 'deploy/rdar stop --run-dir "${RUN}"' EXIT
echo "run: monitor for ${SECS} s (Ctrl-C ends the run early)"
"${BUILD_DIR}/bin/monitor" --config "${CONFIG}" --duration-s "${SECS}" \
  --plot "${RUN}/results/learning_curves.png" --jsonl "${RUN}/results/monitor.jsonl" || true
trap - EXIT
deploy/rdar stop --run-dir "${RUN}"

cp -f "${RUN}/eval/reports.jsonl" "${RUN}/results/eval_reports.jsonl" 2>/dev/null || true
if [ -s "${RUN}/results/eval_reports.jsonl" ]; then
  tail -n 1 "${RUN}/results/eval_reports.jsonl" > "${RUN}/results/last_eval_report.json"
fi
cp -rf "${RUN}/logs" "${RUN}/results/" 2>/dev/null || true
echo
echo "run: results in ${RUN}/results:"
ls -1 "${RUN}/results"
[ -s "${RUN}/results/last_eval_report.json" ] && { echo "last evaluation:"; cat "${RUN}/results/last_eval_report.json"; }
exit 0
