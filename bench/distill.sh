#!/usr/bin/env bash
# Reward quality on pixels: a distilled student against its teacher on the same held-out episodes
# (the reward report's seeds 0.., never distillation data), and the student's cost.
#
#   bash bench/distill.sh STUDENT_DIR OUT_DIR [TEACHER_PRESET] [EPISODES]
#
# Writes OUT_DIR/teacher (the PRIVILEGED surrogate teacher as it scores: with its per-frame noise),
# OUT_DIR/teacher-noise-free (the same without noise: the signal a student can learn from
# pixels), OUT_DIR/student (the student through the same scorer, shaping and views), and
# OUT_DIR/cost.json (bench/distill_cost.py). Each report holds VOC per micro-task and overall
# with 95% intervals, per-view VOC, and the wide_view and single-prompt variants.
# python bench/distill_table.py OUT_DIR prints them side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
STUDENT=${1:?student folder}
OUT=${2:?output folder}
TEACHER=${3:-surrogate}
EPISODES=${4:-20}
R=${RMTL:-.venv/bin/rmtl}
PY=${PYTHON:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p "$OUT"
V=base,single_prompt,wide_view,shaping=calibrated
"$R" reward-report "$TEACHER" --episodes "$EPISODES" --variants "$V" --out "$OUT/teacher"
"$R" reward-report "$TEACHER" --episodes "$EPISODES" --variants "$V" \
  --set vlm.surrogate.noise=0 --out "$OUT/teacher-noise-free"
"$R" reward-report "$TEACHER" --episodes "$EPISODES" --variants "$V" \
  --set vlm.pretrained="$STUDENT" --out "$OUT/student"
"$PY" bench/distill_cost.py "$STUDENT" --steps 300000 --json "$OUT/cost.json"
"$PY" bench/distill_table.py "$OUT"
