"""A sweep's bookkeeping: each trial's state file and status, and whether a run is in use.

Read by the sweep runner, its report and ``rmtl compare --sweep``; it imports none of them.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from rmtl.sweep.spec import Trial

__all__ = ["is_locked", "read_state", "state_path", "trial_status", "write_state"]


def state_path(sweep_dir: Path, name: str) -> Path:
    return Path(sweep_dir) / "state" / f"{name}.json"


def read_state(sweep_dir: Path, name: str) -> dict:
    with contextlib.suppress(ValueError, OSError):
        return json.loads(state_path(sweep_dir, name).read_text())
    return {"status": "new", "attempts": []}


def write_state(sweep_dir: Path, name: str, data: dict) -> None:
    path = state_path(sweep_dir, name)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def trial_status(sweep_dir: Path, trial: Trial) -> str:
    """``done`` (trained and evaluated), ``partial`` (has a checkpoint) or ``new``."""
    if read_state(sweep_dir, trial.name).get("status") == "done":
        return "done"
    ckdir = trial.run_dir(sweep_dir) / "checkpoints"
    if ckdir.is_dir() and any(p.name.startswith("step_") for p in ckdir.iterdir()):
        return "partial"
    return "new"


def is_locked(run_dir: Path) -> bool:
    """Whether an rmtl process holds the run directory's lock."""
    import fcntl

    from rmtl.run.lock import LOCK_NAME

    path = Path(run_dir) / LOCK_NAME
    if not path.exists():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)
