"""Tasks as data: one :class:`~rmtl.tasks.base.TaskSpec` per task, in a registry.

The config's ``task`` key names the spec (``fetch_lift``, the paper's grasp-and-lift, is the
default); :func:`get_task` returns it. Shipped tasks are imported on first use; a new task is a
module that builds a spec and calls :func:`register` (README, "RMTL on your own task").
"""

from __future__ import annotations

import importlib

from rmtl.tasks.base import (
    Chain,
    MicroTask,
    Privileged,
    Report,
    RuleSpec,
    Scene,
    SceneFacts,
    Starts,
    StartState,
    StepContext,
    Success,
    TaskSpec,
    VisualEdits,
)
from rmtl.tasks.vocab import JointStart

__all__ = [
    "Chain",
    "JointStart",
    "Privileged",
    "Report",
    "RuleSpec",
    "Scene",
    "SceneFacts",
    "Starts",
    "Success",
    "DEFAULT_TASK",
    "ENTRY_POINTS",
    "TASKS_ENV",
    "TaskModuleError",
    "MicroTask",
    "StartState",
    "StepContext",
    "TaskSpec",
    "UnknownTaskError",
    "VisualEdits",
    "get_task",
    "load_task_modules",
    "portable",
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
    "franka_kitchen": "rmtl.tasks.franka_kitchen",
}
_REGISTRY: dict[str, TaskSpec] = {}


class UnknownTaskError(ValueError):
    """A task name that is neither shipped nor registered (nor in ``RMTL_TASKS``)."""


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
    _LOADED.pop(name, None)
    _FROM_TASKS_ENV.pop(name, None)


def task_names() -> list[str]:
    """Every task that :func:`get_task` knows: the shipped ones, any registered since, and those
    of ``RMTL_TASKS`` and the ``rmtl.tasks`` entry points."""
    load_task_modules()
    return sorted(set(_BUILTIN) | set(_REGISTRY))


TASKS_ENV = "RMTL_TASKS"
"""Environment variable: modules that register tasks of your own, imported before a task name is
looked up -- module names (``my_pkg.tasks``) or ``.py`` file paths, separated by commas. Every
``rmtl`` command reads it, and child processes (sweep trials, env workers) inherit it."""
ENTRY_POINTS = "rmtl.tasks"
"""Entry-point group: an installed package of yours declares
``[project.entry-points."rmtl.tasks"] touch = "my_pkg.tasks"`` and every ``rmtl`` command finds
the task without an environment variable (each entry point's module is imported; its import
registers the task)."""
_LOADED: dict[str, str] = {}  # task name -> where it came from (RMTL_TASKS=..., entry point ...)
_IMPORTED: set[str] = set()  # the RMTL_TASKS entries and entry points imported (each once)
_FROM_TASKS_ENV: dict[str, str] = {}  # task name -> the RMTL_TASKS module (file: absolute path)


class TaskModuleError(UnknownTaskError):
    """A module named by ``RMTL_TASKS`` or an ``rmtl.tasks`` entry point that does not import."""


def _import_task_module(ref: str, origin: str) -> None:
    import importlib.util
    import sys
    from pathlib import Path

    before = set(_REGISTRY)
    where = ref  # what a run records: a module name, or the file's absolute path
    try:
        if ref.endswith(".py") or "/" in ref:
            path = Path(ref).expanduser().resolve()
            where = str(path)
            if not path.is_file():
                raise TaskModuleError(f"{origin}: {ref}: no such file")
            mod_name = f"rmtl_user_tasks_{path.stem}"
            spec = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module  # dataclasses look a class's module up by name
            spec.loader.exec_module(module)
        else:
            importlib.import_module(ref)
    except TaskModuleError:
        raise
    except Exception as exc:  # noqa: BLE001 - the user's module: say which and why, in one line
        raise TaskModuleError(
            f"{origin}: {ref} failed to import: {type(exc).__name__}: {exc}"
        ) from None
    for name in set(_REGISTRY) - before:
        _LOADED[name] = f"{origin} ({ref})"
        if origin == TASKS_ENV:
            _FROM_TASKS_ENV[name] = where


def load_task_modules() -> None:
    """Import the modules of ``RMTL_TASKS`` and of the ``rmtl.tasks`` entry points (each once)."""
    import os
    from importlib.metadata import entry_points

    refs = [r.strip() for r in os.environ.get(TASKS_ENV, "").split(",") if r.strip()]
    for ref in refs:
        if ref not in _IMPORTED:
            _IMPORTED.add(ref)
            _import_task_module(ref, TASKS_ENV)
    for ep in entry_points(group=ENTRY_POINTS):
        key = f"entry point {ep.name}"
        if key not in _IMPORTED:
            _IMPORTED.add(key)
            _import_task_module(ep.value.split(":")[0], f"the {ENTRY_POINTS} {key}")


def task_module(name: str) -> str | None:
    """The ``RMTL_TASKS`` entry that registered task ``name`` (a module name, or a ``.py`` file's
    absolute path), or None: a shipped task, an entry point's (every command finds those without
    help) or one registered in this process by code. A run records it (``meta.json``): reading
    the run where the task is unknown names that module in its one-line error."""
    return _FROM_TASKS_ENV.get(name)


def portable(spec: TaskSpec):
    """What to send an env worker process for ``spec``: the spec itself, or -- for a task that
    ``RMTL_TASKS`` or an entry point registered, whose module a worker cannot import by name --
    a loader (``get_task`` of its name) the worker calls, importing the module itself."""
    import functools

    return functools.partial(get_task, spec.name) if spec.name in _LOADED else spec


def get_task(name: str | None = None) -> TaskSpec:
    """The spec of task ``name`` (None: :data:`DEFAULT_TASK`): a shipped one, one registered in
    this process, or one that ``RMTL_TASKS`` or an ``rmtl.tasks`` entry point registers."""
    name = DEFAULT_TASK if name is None else name
    if name not in _REGISTRY and name in _BUILTIN:
        importlib.import_module(_BUILTIN[name])
    if name not in _REGISTRY:
        load_task_modules()
    if name not in _REGISTRY:
        raise UnknownTaskError(
            f"unknown task {name!r}; tasks: {', '.join(task_names())} (a task of your own: "
            f"{TASKS_ENV}=my_tasks.py, a module path or file that registers it, or an "
            f"{ENTRY_POINTS!r} entry point of your package)"
        )
    return _REGISTRY[name]
