"""Tasks as data: one :class:`~rmtl.tasks.base.TaskSpec` per task, in a registry.

The config's ``task`` key names the spec (``fetch_lift``, the paper's grasp-and-lift, is the
default); :func:`get_task` returns it. Shipped tasks are imported on first use; a new task is a
module that builds a spec and calls :func:`register` (README, "RMTL on your own task").
"""

from __future__ import annotations

import importlib

from rmtl.tasks.base import MicroTask, StartState, StepContext, TaskSpec, VisualEdits

__all__ = [
    "DEFAULT_TASK",
    "MicroTask",
    "StartState",
    "StepContext",
    "TaskSpec",
    "UnknownTaskError",
    "VisualEdits",
    "get_task",
    "register",
    "task_names",
]

DEFAULT_TASK = "fetch_lift"
"""The paper's task; configs without a ``task`` key (every run directory written before tasks
were data) are this one."""

# Shipped tasks: name -> module that registers it when imported.
_BUILTIN = {
    "fetch_lift": "rmtl.tasks.fetch_lift",
    "fetch_pick_place": "rmtl.tasks.fetch_pick_place",
    "fetch_push": "rmtl.tasks.fetch_push",
}
_REGISTRY: dict[str, TaskSpec] = {}


class UnknownTaskError(ValueError):
    """A task name that is neither shipped nor registered."""


def register(spec: TaskSpec, replace: bool = False) -> TaskSpec:
    """Add ``spec`` to the registry under ``spec.name`` (``replace``: overwrite one of that name)."""
    if not isinstance(spec, TaskSpec):
        raise TypeError(f"register() takes a TaskSpec, not {type(spec).__name__}")
    if spec.name in _REGISTRY and not replace and _REGISTRY[spec.name] is not spec:
        raise ValueError(f"task {spec.name!r} is already registered (replace=True to overwrite)")
    _REGISTRY[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a registered task (tests that register toy tasks clean up with this)."""
    _REGISTRY.pop(name, None)


def task_names() -> list[str]:
    """Every task that :func:`get_task` knows: the shipped ones and any registered since."""
    return sorted(set(_BUILTIN) | set(_REGISTRY))


def get_task(name: str | None = None) -> TaskSpec:
    """The spec of task ``name`` (None: :data:`DEFAULT_TASK`)."""
    name = DEFAULT_TASK if name is None else name
    if name not in _REGISTRY and name in _BUILTIN:
        importlib.import_module(_BUILTIN[name])
    if name not in _REGISTRY:
        raise UnknownTaskError(f"unknown task {name!r}; tasks: {', '.join(task_names())}")
    return _REGISTRY[name]
