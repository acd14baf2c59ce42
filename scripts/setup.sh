#!/usr/bin/env bash
# Create .venv (if missing) and install rmtl with its test, video and ray extras.
# torch/torchvision are pinned to the pair that installs from the reference machines' disk.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import rmtl, torch, mujoco, open_clip, stable_baselines3, sb3_contrib, ray.tune" 2>/dev/null \
   || [ pyproject.toml -nt .venv/.rmtl-installed ]; then
  .venv/bin/pip install --quiet --upgrade pip
  .venv/bin/pip install --quiet "torch==2.14.1" "torchvision==0.29.1"
  .venv/bin/pip install --quiet -e ".[dev,video,ray]"
  touch .venv/.rmtl-installed
fi
