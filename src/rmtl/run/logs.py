"""Reading a run's JSON-lines logs (``metrics.jsonl``, ``eval.jsonl``, ``curriculum.jsonl``), how
often progress bars write, whether a run's worker is parked (:class:`ParkedWatch`), and where the
domain rooms' status lines go (:func:`say`: they never print themselves)."""

from __future__ import annotations

import json
import sys
from collections import deque
from pathlib import Path


def _to_terminal(msg: str, out: bool, end: str) -> None:
    # a plain print, no lock taken: say() is also called from signal handlers
    print(msg, file=sys.stdout if out else sys.stderr, end=end, flush=True)


_sink = _to_terminal


def say(msg: str, *, out: bool = False, end: str = "\n") -> None:
    """A status line of the domain rooms (training, evaluation, sweeps): to the sink, by default
    the terminal's stderr (``out``: stdout, for what a command reports). A library user collects
    or silences them with :func:`set_sink`."""
    _sink(msg, out, end)


def set_sink(fn=None):
    """Send :func:`say`'s lines to ``fn(msg, out, end)`` (None: back to the terminal); returns
    the sink it replaces."""
    global _sink
    old, _sink = _sink, fn or _to_terminal
    return old


def bar_interval() -> float:
    """tqdm's ``mininterval``: 0.5 s on a terminal; in a log file (no TTY) a line every 30 s, not
    one every few steps."""
    return 0.5 if sys.stderr.isatty() else 30.0


def read_jsonl(path: Path) -> list[dict]:
    """Every row of a JSON-lines file; a missing file is empty, and blank lines and lines torn by
    a kill or a full disk (not a JSON object) are dropped. ``NAME.jsonl`` that is missing is read
    from ``NAME.jsonl.gz`` where that exists (logs archived beside results)."""
    path = Path(path)
    gz = path.with_name(path.name + ".gz")
    if not path.is_file() and gz.is_file():
        import gzip

        data = gzip.decompress(gz.read_bytes())
    elif path.is_file():
        data = path.read_bytes()
    else:
        return []
    rows = []
    for raw in data.splitlines():
        try:  # a line of invalid UTF-8 (a torn write, a damaged disk) is dropped like a torn one
            row = json.loads(raw.decode("utf-8"))
        except ValueError:  # UnicodeDecodeError is a ValueError
            continue
        if isinstance(row, dict):
            rows.append(row)
    return rows


# A parked worker: over the last PARKED_STEPS env steps one micro-task held at least PARKED_SHARE of
# the steps (mean over the rollouts) while the rolling success of the last 100 episodes never rose
# above PARKED_SUCCESS. That is how a run looks when its reward pays a micro-task without progress
# in it: ``banded`` shaping's failed seeds and the zero-signal controls sit in grasp for 95-96% of
# their last 100k steps, a lucky success in a hundred episodes now and then (docs/reward_report.md).
PARKED_SHARE = 0.9
PARKED_SUCCESS = 0.02
PARKED_STEPS = 100_000


class ParkedWatch:
    """Follows metrics rows (``share_<micro-task>``, ``rolling_success_100``) one at a time and
    judges the trailing ``min_steps`` env steps: parked when one micro-task's mean share over
    them is at least ``share`` and the rolling success stayed at or below ``success``.

    Args:
        share: The mean share of the steps one micro-task must hold.
        success: The highest rolling success (last 100 episodes) a parked worker shows.
        min_steps: The trailing window, in env steps (a run shorter than it is never parked).
    """

    def __init__(
        self,
        share: float = PARKED_SHARE,
        success: float = PARKED_SUCCESS,
        min_steps: int = PARKED_STEPS,
    ):
        self.share, self.success, self.min_steps = float(share), float(success), int(min_steps)
        self._rows: deque = deque()  # (env_steps, {micro-task: share}, rolling success)
        self._parked = False

    def observe(self, row: dict) -> bool:
        """Take one row; True when the worker becomes parked (again after a stretch out of it)."""
        shares = {k[6:]: v for k, v in row.items() if k.startswith("share_") and v is not None}
        step = int(row["env_steps"])
        self._rows.append((step, shares, row.get("rolling_success_100")))
        while len(self._rows) > 1 and self._rows[1][0] <= step - self.min_steps:
            self._rows.popleft()  # keep one row at or before the window's start
        was, self._parked = self._parked, self.stretch is not None
        return self._parked and not was

    @property
    def stretch(self) -> dict | None:
        """The trailing window when it is parked: ``{"micro_task", "from_step", "to_step",
        "share"}`` (``share``: the micro-task's mean share over the window), else None."""
        rows = self._rows
        if not rows or rows[-1][0] - rows[0][0] < self.min_steps:
            return None
        if any(r is None or not r <= self.success for _, _, r in rows):  # None/NaN: no episodes
            return None
        names = {k for _, sh, _ in rows for k in sh}
        if not names:
            return None
        mean = {k: sum(sh.get(k, 0.0) for _, sh, _ in rows) / len(rows) for k in names}
        task = max(mean, key=mean.get)
        if mean[task] < self.share:
            return None
        return {
            "micro_task": task,
            "from_step": rows[0][0],
            "to_step": rows[-1][0],
            "share": mean[task],
        }

    def message(self) -> str:
        """The one-line warning for the current parked stretch."""
        s = self.stretch
        assert s is not None
        return (
            f"warning: the worker is parked in {s['micro_task']}: {s['share']:.0%} of the steps "
            f"from env step {s['from_step']:,} to {s['to_step']:,}, rolling success at most "
            f"{self.success:.2f}; the reward pays it there without progress (banded shaping and "
            'the zero-signal controls do) -- see docs/reward_report.md, "A parked worker"'
        )


def parked_stretch(rows: list[dict], **kw) -> dict | None:
    """Whether a run's metrics rows end parked (:class:`ParkedWatch`): its stretch, or None."""
    watch = ParkedWatch(**kw)
    for row in rows:
        watch.observe(row)
    return watch.stretch
