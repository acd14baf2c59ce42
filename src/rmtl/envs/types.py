"""The data an env exchanges with a task spec (plain types; no task's facts).

:class:`~rmtl.envs.fetch.FetchTaskEnv` executes a :class:`StartState`, passes a
:class:`StepContext` to the task's outcome function, and applies :class:`VisualEdits` when it
compiles the scene. They live here, at the bottom of the package, so that ``rmtl.envs`` imports
nothing above it; :mod:`rmtl.tasks.base` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StartState:
    """A start state for the env to execute: where the object rests, the goal, where the
    gripper (its grip site) is driven to before the episode, and the finger opening."""

    object_pos: np.ndarray
    goal: np.ndarray
    gripper: np.ndarray
    fingers: float


@dataclass(frozen=True)
class StepContext:
    """What a task's success/outcome function may read beyond the task state of one step."""

    rest_height: float
    """The object's resting height (centre) on the table."""
    grasped: bool
    """Both fingers touch the object (contacts, from the simulator)."""
    object_start: np.ndarray
    """Where the object started this episode."""


@dataclass(frozen=True)
class VisualEdits:
    """Task-specific appearance edits on top of the common visual domain."""

    show_goal: bool = False
    """Keep the goal marker (site ``target0``) visible."""
    goal_rgba: tuple[float, float, float, float] = (0.1, 0.75, 0.15, 1.0)
    """Its colour when shown."""
    goal_size: float | None = None
    """Its radius in metres when shown (None: the stock size)."""
