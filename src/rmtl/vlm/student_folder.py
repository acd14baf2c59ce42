"""What a distilled student folder says of itself, read without torch (the config reads it).

:mod:`rmtl.vlm.student` builds and loads the network; this module only reads ``config.json``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from rmtl.errors import WeightsError
from rmtl.run.fs import file_sha256

__all__ = [
    "CONFIG_NAME",
    "FORMAT",
    "WEIGHTS_NAME",
    "StudentFacts",
    "file_sha256",
    "is_student_dir",
    "missing_prompts",
    "read_student_config",
    "signal_figures",
    "signal_warning",
    "student_facts",
]

FORMAT = "rmtl-student/1"
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


def is_student_dir(path) -> bool:
    """Whether ``path`` is a folder with a student's ``config.json`` (its ``format`` key; the
    file is tens of kB, read whole)."""
    if not path or not isinstance(path, (str, os.PathLike)):
        return False
    cfg = Path(path).expanduser() / CONFIG_NAME
    try:
        if not cfg.is_file():
            return False
        meta = json.loads(cfg.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("format") == FORMAT


def read_student_config(path) -> dict:
    """The folder's ``config.json`` (one-line :class:`WeightsError` if it is not a student's)."""
    p = Path(path).expanduser()
    try:
        meta = json.loads((p / CONFIG_NAME).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WeightsError(
            f"vlm.pretrained: {p / CONFIG_NAME} cannot be read as a student config ({exc})"
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise WeightsError(
            f"vlm.pretrained: {p} is not a distilled student folder (config.json format "
            f"{meta.get('format') if isinstance(meta, dict) else None!r}, expected {FORMAT})"
        )
    return meta


@dataclass(frozen=True)
class StudentFacts:
    """What a config needs to know of a student folder without loading its weights."""

    architecture: str
    resolution: int
    task: str
    prompts: tuple[str, ...]
    teacher_privileged: bool
    teacher: str


def student_facts(path) -> StudentFacts:
    meta = read_student_config(path)
    return StudentFacts(
        architecture=str(meta["architecture"]),
        resolution=int(meta["resolution"]),
        task=str(meta["task"]),
        prompts=tuple(meta["prompts"]),
        teacher_privileged=bool(meta["teacher"].get("privileged", False)),
        teacher=str(meta["teacher"].get("model", "?")),
    )


def missing_prompts(facts: StudentFacts, prompts: list[str]) -> list[str]:
    have = set(facts.prompts)
    return [p for p in prompts if p not in have]


def signal_figures(sig: dict) -> str:
    """A signal check's within-view correlations, one ``role +0.00`` per prompt."""
    return ", ".join(f"{k} {x:+.2f}" for k, x in sig["within_view_corr"].items())


def signal_warning(meta: dict) -> str | None:
    """A one-line warning where a student follows its teacher within a view on no prompt, on
    every held-out set its folder measured it on (``rmtl distill``'s signal check: the base
    validation and, after a refresh, the latest round's base and policy rollouts); None where it
    follows it on some prompt, or where the folder predates the check."""
    checks = [((meta.get("training") or {}).get("validation") or {}).get("signal")]
    after = ((meta.get("refresh") or {}).get("held_out_error") or {}).get("after") or {}
    checks += [(after.get(k) or {}).get("signal") for k in ("base_rollouts", "policy_rollouts")]
    checks = [c for c in checks if c and c.get("within_view_corr")]
    if not checks or any(c.get("follows") for c in checks):
        return None
    return (
        "warning: this student follows its teacher within a view on no prompt (held-out "
        f"within-view correlations {signal_figures(checks[-1])}, none above "
        f"{checks[-1]['threshold']:.3f}): its reward "
        "is its own function of the image, not the teacher's, so what this run learns is no "
        "evidence of the teacher's signal"
    )
