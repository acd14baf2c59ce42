"""Reading a run's JSON-lines logs (``metrics.jsonl``, ``eval.jsonl``, ``curriculum.jsonl``), and
how often progress bars write."""

from __future__ import annotations

import json
import sys
from pathlib import Path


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

        text = gzip.decompress(gz.read_bytes()).decode()
    elif path.is_file():
        text = path.read_text()
    else:
        return []
    rows = []
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            rows.append(row)
    return rows
