#!/usr/bin/env bash
# The closed-loop comparison of the README (issue 8): every planner on the same seeded highway-env
# episodes, split in two shards (one per core) and merged into one JSON, a Markdown table and a bar plot.
#
#   bash benches/closed_loop.sh                         # intersection-v0, seeds 1000-1299
#   ENV=roundabout-v0 EPISODES=50 bash benches/closed_loop.sh
#
# Seeds 0-99 were used to choose the planner weights (planning_risk_config); the evaluation seeds start
# at 1000. The risk core runs one thread per shard (IRPRED_NUM_THREADS=1), so two shards use two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
IRPRED=${IRPRED:-.venv/bin/irpred}
ENV=${ENV:-intersection-v0}
EPISODES=${EPISODES:-300}
SEED=${SEED:-1000}
LATTICE=${LATTICE:-small}
CONSISTENCY=${CONSISTENCY:-}   # --consistency W when set (the registry default otherwise)
FOLLOWERS=${FOLLOWERS:-}       # --followers score|ignore when set (the registry default otherwise)
KEEP_CLEAR=${KEEP_CLEAR:-}     # --keep-clear on|off when set (the registry default otherwise)
SIDE_PASS=${SIDE_PASS:-}       # --side-pass on|off when set (the environment's registry default otherwise)
START_ACCELS=${START_ACCELS:-} # --start-accelerations LIST when set (e.g. -3,0,2; the registry default otherwise)
CV_HEDGE=${CV_HEDGE:-}         # --cv-hedge W when set (the registry default otherwise)
RESTART_HEDGE=${RESTART_HEDGE:-}  # --restart-hedge W when set (the registry default otherwise)
COMPILE_PREDICTOR=${COMPILE_PREDICTOR:-}  # --compile-predictor when set to 1 (torch.compile; not the evaluated setting)
RISK=${RISK:-}                 # space-separated KEY=VALUE RiskConfig overrides, each passed as --risk KEY=VALUE
CHECKPOINT=${CHECKPOINT:-}     # --checkpoint FILE for the irpred-* planners when set (the shipped reference otherwise)
PLANNERS=${PLANNERS:-idm,yield,cv-risk,irpred-prob,irpred-risk}
OUT=${OUT:-runs/drive}
SHARDS=${SHARDS:-2}
mkdir -p "$OUT"
export IRPRED_NUM_THREADS=1
risk_args=()
for kv in $RISK; do risk_args+=(--risk "$kv"); done
compile_args=()
if [ "$COMPILE_PREDICTOR" = 1 ]; then compile_args=(--compile-predictor); fi
files=()
pids=()
for ((i = 0; i < SHARDS; i++)); do
    f="$OUT/$ENV.shard$i.json"
    files+=("$f")
    nice -n 5 "$IRPRED" drive --compare "$PLANNERS" --env "$ENV" --episodes "$EPISODES" --seed "$SEED" \
        --lattice "$LATTICE" ${CONSISTENCY:+--consistency "$CONSISTENCY"} ${FOLLOWERS:+--followers "$FOLLOWERS"} ${KEEP_CLEAR:+--keep-clear "$KEEP_CLEAR"} ${SIDE_PASS:+--side-pass "$SIDE_PASS"} ${START_ACCELS:+--start-accelerations="$START_ACCELS"} ${CV_HEDGE:+--cv-hedge "$CV_HEDGE"} ${RESTART_HEDGE:+--restart-hedge "$RESTART_HEDGE"} ${compile_args[@]+"${compile_args[@]}"} ${risk_args[@]+"${risk_args[@]}"} ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} --shard "$i/$SHARDS" --json "$f" --quiet > "$OUT/$ENV.shard$i.log" 2>&1 &
    pids+=($!)
done
# each shard's own status: a bare `wait` returns 0 even when a shard failed, and the merge then ran on
# partial or missing shard files (the shortfall showed only in the episodes column)
failed=0
for ((i = 0; i < SHARDS; i++)); do
    if ! wait "${pids[$i]}"; then
        echo "shard $i/$SHARDS failed: see $OUT/$ENV.shard$i.log" >&2
        failed=1
    fi
done
if [ "$failed" = 1 ]; then exit 1; fi
"$IRPRED" drive --merge "${files[@]}" --json "$OUT/$ENV.json" --out-dir "$OUT/$ENV"
