#!/usr/bin/env bash
# The new tasks' measurements (all PRIVILEGED rewards): for TASK (pick_place or push), the oracle
# worker, the surrogate VLM worker and its zero-signal control, each evaluated on 200 paired seeds
# at d = 1 (pick-and-place also split by goals on the table / in the air), and the reward report
# of the surrogate. Stage 2 on a task: PRESET=pick_place/oracle bash bench/stage2.sh.
#
#   TASK=pick_place bash bench/tasks.sh          # presets' budgets: 1M steps (push: 500k)
#   TASK=push STEPS=300000 RUNS="surrogate zero_signal" bash bench/tasks.sh
#
# Each run has one torch thread, so two can share the cores. Results land in runs/tasks-$TASK/.
set -euo pipefail
cd "$(dirname "$0")/.."
TASK=${TASK:-pick_place}
OUT=${OUT:-runs/tasks-$TASK}
RUNS=${RUNS:-oracle surrogate zero_signal}
EPISODES=${EPISODES:-200}
R=.venv/bin/rmtl
export MUJOCO_GL=${MUJOCO_GL:-egl}
common=(--set run.out_dir="$OUT" --set run.progress=false --set run.threads=1)
[ -n "${STEPS:-}" ] && common+=(--set run.total_steps="$STEPS")
mkdir -p "$OUT"
[ -d "$OUT/rr-surrogate" ] || $R reward-report "$TASK/surrogate" --episodes 20 --out "$OUT/rr-surrogate"
for run in $RUNS; do
  [ -d "$OUT/$run" ] || $R train "$TASK/$run" "${common[@]}" --set run.name="$run"
  $R eval "$OUT/$run" --episodes "$EPISODES" --seed 0 --json "$OUT/$run-eval.json"
  if [ "$TASK" = pick_place ]; then
    .venv/bin/python bench/goal_split.py "$OUT/$run" --episodes "$EPISODES"
  fi
done
