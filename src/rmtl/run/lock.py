"""One process per run directory: an OS file lock, released on any exit (even SIGKILL)."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from rmtl.errors import RmtlError

LOCK_NAME = ".lock"


class RunLock:
    """``fcntl.flock`` on ``RUN_DIR/.lock``, which also records the holder's pid.

    Args:
        run_dir: The run directory.
    """

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        if self.path.is_dir():
            raise RmtlError(
                f"{self.path} is a folder, but rmtl keeps its run lock in a file there; remove "
                f"the folder (rmdir {self.path}) and retry"
            )
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RmtlError(
                f"{self.path.parent} is in use by another rmtl process (pid {holder}); wait for "
                "it to finish or stop it first"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
