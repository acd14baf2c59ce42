"""Reading a run's JSON-lines logs (``metrics.jsonl``, ``eval.jsonl``, ``curriculum.jsonl``)."""

from __future__ import annotations

import json
from pathlib import Path


def read_jsonl(path: Path) -> list[dict]:
    """Every row of a JSON-lines file; a missing file is empty, and blank lines and lines torn by
    a kill or a full disk (not a JSON object) are dropped."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            rows.append(row)
    return rows
