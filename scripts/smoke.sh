#!/usr/bin/env bash
# The main job on a fresh machine: install, then train the offline `smoke` preset end to end
# (rendering, random-weight VLM scoring, shaping, curriculum, rule, PPO, eval, checkpoints).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
exec .venv/bin/rmtl train smoke "$@"
