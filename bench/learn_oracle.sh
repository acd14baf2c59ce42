#!/usr/bin/env bash
# The oracle preset for 300k env steps on this machine, then 200 random-init paired-seed episodes.
# Target: >= 90% final success within 300k steps (PPO + curriculum + rule + termination wired right).
#   bash bench/learn_oracle.sh [extra --set overrides]
set -euo pipefail
cd "$(dirname "$0")/.."
name=oracle-bench-$(date +%Y%m%d-%H%M%S)
start=$(date +%s)
.venv/bin/rmtl train oracle --set run.name="$name" --set eval.every_steps=25000 "$@"
end=$(date +%s)
echo "wall time: $((end - start)) s (including startup and evaluations)"
.venv/bin/python bench/summarize_run.py "runs/$name"
.venv/bin/rmtl eval "runs/$name" --episodes 200 --seed 0 --difficulty 1 --json "runs/$name/final_eval.json"
