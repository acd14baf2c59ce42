"""Package layering: run machinery below training and evaluation, no train <-> eval cycle."""

from __future__ import annotations

import ast
import collections
from pathlib import Path

import rmtl

SRC = Path(rmtl.__file__).parent


def _deps() -> dict[str, set[str]]:
    deps: dict[str, set[str]] = collections.defaultdict(set)
    for f in SRC.rglob("*.py"):
        pkg = f.relative_to(SRC).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(f.read_text())):  # lazy imports inside functions too
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rmtl."):
                deps[pkg].add(node.module.split(".")[1])
    return deps


def test_eval_and_run_never_import_train():
    d = _deps()
    assert "train" not in d["eval"], d["eval"]
    assert "train" not in d["run"] and "eval" not in d["run"], d["run"]
