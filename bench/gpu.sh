#!/usr/bin/env bash
# The prepared GPU check (bench/gpu.py): PE-Core-bigG-14-448 throughput in bf16 (eager and
# torch.compile) at batch 64/96/128 against the FLOP bound, peak GPU memory, then the pipeline at
# paper settings synchronous vs overlapped; all figures in one JSON; then the distilled student's
# img/s (bench/distill_cost.py) in a second JSON beside it. Under 9 minutes on an H100.
#
#   bash bench/gpu.sh [OUT.json]           # on a machine with a CUDA GPU
#   bash bench/gpu.sh --dry-run [OUT.json] # the same, reduced, on the CPU (the test suite runs it)
#
# The device tool's runs write under $OUT; the JSON goes there when it is set.
set -euo pipefail
cd "$(dirname "$0")/.."
DRY=()
if [ "${1:-}" = "--dry-run" ]; then DRY=(--dry-run); shift; fi
OUT_JSON=${1:-${OUT:-.}/gpu-bench.json}
PY=${PYTHON:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
LIMIT=${LIMIT:-420}  # 7 minutes (+ 2 for the student): what is measured by then is in the JSON already
timeout "$LIMIT" "$PY" bench/gpu.py "${DRY[@]}" --out "$OUT_JSON"
# the distilled student's throughput (a PE-Core-T-16-384 at 64 px; bf16 on the GPU) and its FLOPs
# against bigG's, beside it (bench/distill_cost.py; a minute at most)
timeout 120 "$PY" bench/distill_cost.py --iters 3 --json "${OUT_JSON%.json}-student.json"
