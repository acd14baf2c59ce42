#!/usr/bin/env bash
# Install (if needed), lint, and run the whole test suite. Fails on lint errors and when no
# tests ran (pytest exit code 5 is non-zero).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/ruff check src tests bench
.venv/bin/ruff format --check src tests bench
# Two pytest-xdist workers (RMTL_TEST_WORKERS; 0 runs in one process), a whole file per worker
# (tests/conftest.py): a module's fixtures are built once; the Ray files share one worker.
.venv/bin/python -m pytest -n "${RMTL_TEST_WORKERS:-2}" --dist loadgroup "$@"
