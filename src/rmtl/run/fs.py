"""Filesystem failures as one line: what could not be written, why, and what to do.

A full disk, a read-only mount, a missing permission or a folder where a file should be are the
user's to fix, not bugs: the CLI prints :func:`describe_os_error`'s line instead of a traceback.
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

from rmtl.errors import FilesystemError

_HINTS = {
    errno.ENOSPC: "free some space or write elsewhere (run.out_dir / --out)",
    errno.EDQUOT: "your disk quota is used up; free some space or write elsewhere",
    errno.EROFS: "the filesystem is read-only; write elsewhere (run.out_dir / --out)",
    errno.EACCES: "no permission; fix the folder's permissions or write elsewhere",
    errno.EPERM: "not permitted; fix the folder's permissions or write elsewhere",
    errno.EISDIR: "a folder is in the way; remove it or choose another name",
    errno.ENOTDIR: "a file is in the way where a folder is needed; remove it or choose another",
}
FS_ERRNOS = frozenset(_HINTS)


def describe_os_error(exc: OSError) -> str | None:
    """One line for a filesystem error a user can fix (None for any other ``OSError``)."""
    if exc.errno not in FS_ERRNOS:
        return None
    where = exc.filename if exc.filename is not None else "a file"
    reason = exc.strerror or os.strerror(exc.errno)
    return f"cannot write {where}: {reason}; {_HINTS[exc.errno]}"


def file_sha256(path: Path) -> str:
    """The SHA-256 hex digest of a file, read in 1 MiB chunks."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_can_create(path: Path, what: str) -> None:
    """Fail now, in one line, if ``path`` (a folder to be made or filled later) cannot be
    written: its nearest existing ancestor must be a writable folder."""
    p = Path(path).expanduser().absolute()
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise FilesystemError(f"{what} {path}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        ro = _read_only(probe)
        why = "is on a read-only filesystem" if ro else "is not writable by you"
        raise FilesystemError(f"{what} {path}: {probe} {why}; choose a writable folder")


def _read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def disk_is_full(path: Path, below: int = 1 << 20) -> bool:
    """Whether the filesystem holding ``path`` has less than ``below`` bytes free."""
    try:
        return shutil.disk_usage(path).free < below
    except OSError:
        return False


def make_dirs(path: Path) -> list[Path]:
    """``mkdir -p``; returns the folders it created, outermost first (to undo with
    :func:`remove_created`)."""
    p = Path(path)
    missing = []
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    Path(path).mkdir(parents=True, exist_ok=True)
    return list(reversed(missing))


def remove_created(created: list[Path]) -> None:
    """Remove folders :func:`make_dirs` created, innermost first, while they are empty."""
    for d in reversed(created):
        try:
            d.rmdir()
        except FileNotFoundError:
            continue
        except OSError:  # not empty (something else writes there): leave it and its parents
            return
