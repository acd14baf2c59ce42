#!/usr/bin/env bash
# The learnability frontier (PRIVILEGED surrogate VLM): surrogate settings x shaping modes, each
# trained 300k env steps with 16 envs, then 200 paired-seed episodes at d = 1; each setting's VOC
# from `rmtl reward-report`. Prints one table (bench/learnability_table.py).
#
#   bash bench/learnability.sh                       # every cell: 4 settings x 3 shapings
#   CELLS="easy:calibrated default:calibrated zero_signal:calibrated" bash bench/learnability.sh
#   STEPS=150000 bash bench/learnability.sh          # a shorter budget
#   THREADS=1 bash bench/learnability.sh             # one torch thread (when something else
#                                                    # shares the cores: oversubscribed torch
#                                                    # threads made two runs 8x slower here)
#   SET="env.vec_env=dummy" bash bench/learnability.sh   # more overrides for every cell (the
#                                                    # surrogate renders nothing, so in-process
#                                                    # envs save 16 worker processes' memory);
#                                                    # each setting's VOC is measured with them
#
# Settings: easy, default, hard, zero_signal (presets surrogate, surrogate/*); shapings: calibrated
# (default), banded (leans on the rule's staircase), literal (the first formula: bonus only).
# One cell takes ~20 min on 2 CPU cores. Results land in runs/learnability/.
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-300000}
OUT=${OUT:-runs/learnability}
CELLS=${CELLS:-$(for s in easy default hard zero_signal; do for m in calibrated banded literal; do printf '%s:%s ' "$s" "$m"; done; done)}
R=${RMTL:-.venv/bin/rmtl}  # (tests point RMTL at a stand-in that records its arguments)
mkdir -p "$OUT"
preset() { if [ "$1" = default ]; then echo surrogate; else echo "surrogate/$1"; fi; }
sets=()
for o in ${SET:-}; do sets+=(--set "$o"); done
for cell in $CELLS; do
  setting=${cell%%:*}
  voc="$OUT/voc-$setting"
  # the VOC is measured with the cells' own overrides (SET); a report made with others is redone
  if [ ! -f "$voc/report.json" ] || [ "$(cat "$voc/set.txt" 2>/dev/null)" != "${SET:-}" ]; then
    rm -rf "$voc"
    $R reward-report "$(preset "$setting")" --episodes 20 --variants base \
      ${sets[@]+"${sets[@]}"} --out "$voc" > /dev/null
    printf '%s' "${SET:-}" > "$voc/set.txt"
  fi
done
for cell in $CELLS; do
  setting=${cell%%:*}
  shaping=${cell##*:}
  name="$setting-$shaping"
  if [ -f "$OUT/$name/final_eval.json" ]; then
    echo "skip $name (done)"
    continue
  fi
  start=$(date +%s)
  if [ -d "$OUT/$name/checkpoints" ]; then
    $R train --resume "$OUT/$name"
  else
    $R train "$(preset "$setting")" --set run.name="$name" --set run.out_dir="$OUT" \
      --set shaping.mode="$shaping" --set run.total_steps="$STEPS" --set eval.every_steps=50000 \
      --set run.progress=false ${THREADS:+--set run.threads=$THREADS} ${sets[@]+"${sets[@]}"}
  fi
  $R eval "$OUT/$name" --episodes 200 --seed 0 --difficulty 1 \
    --json "$OUT/$name/final_eval.json" > /dev/null
  echo "$name: $(( $(date +%s) - start )) s"
done
${PYTHON:-.venv/bin/python} bench/learnability_table.py "$OUT"
