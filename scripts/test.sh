#!/usr/bin/env bash
# Install (if needed), lint, and run the whole test suite. Fails on lint errors and when no
# tests ran (pytest exit code 5 is non-zero).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/ruff check src tests bench
.venv/bin/ruff format --check src tests bench
.venv/bin/python -m pytest "$@"
