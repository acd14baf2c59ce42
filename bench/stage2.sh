#!/usr/bin/env bash
# The paper's comparison with a PRIVILEGED reward (oracle by default, or surrogate): a Stage-1
# worker (rule), the non-hierarchical worker (no phase one-hot, same rule-switched reward), Stage 2
# (learned manager) over the first, then `rmtl compare` on 1000 paired seeds at d = 1.
#
#   bash bench/stage2.sh                   # oracle reward
#   PRESET=surrogate bash bench/stage2.sh  # surrogate VLM reward
#   MANAGER_SET="selector.segment_return=rule_reward selector.baseline=value" OUT=runs/s2-fixed \
#     bash bench/stage2.sh                 # overrides for the Stage-2 run only (docs/results.md:
#                                          # the choice-invariant return + value baseline)
#
# Each run has one torch thread, so two can share the cores. Results land in runs/stage2-$PRESET/.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=${PRESET:-oracle}
OUT=${OUT:-runs/stage2-$PRESET}
EPISODES=${EPISODES:-1000}
R=.venv/bin/rmtl
common=(--set run.out_dir="$OUT" --set run.progress=false --set run.threads=1)
mkdir -p "$OUT"
[ -d "$OUT/worker" ] || $R train "$PRESET" "${common[@]}" --set run.name=worker
[ -d "$OUT/plain" ] || $R train "$PRESET" "${common[@]}" --set run.name=plain --set env.phases=false
[ -d "$OUT/manager" ] || $R train stage2 --worker "$OUT/worker" "${common[@]}" --set run.name=manager \
  $(for o in ${MANAGER_SET:-}; do printf -- '--set %s ' "$o"; done)
$R compare "$OUT/manager" "$OUT/worker" "$OUT/plain" --episodes "$EPISODES" --seed 0 --out "$OUT/compare"
