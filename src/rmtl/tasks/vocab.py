"""The vocabulary a task is written in: plain types, no task's facts and no engine.

A :class:`~rmtl.tasks.base.TaskSpec` is built from these, and the engine (:mod:`rmtl.envs`)
executes them: the env runs a :class:`StartState`, passes a :class:`StepContext` to the task's
outcome function, applies its :class:`VisualEdits`, renders its :class:`CameraSpec` cameras and
steps its :class:`CurriculumStage` levels. They live with the tasks, which import nothing of the
engine; the engine imports them from here (``rmtl.envs.types``, ``rmtl.envs.cameras`` and
``rmtl.envs.curriculum`` keep the old names).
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


@dataclass(frozen=True)
class CameraSpec:
    """One free camera.

    Attributes:
        name: Label used in configs, plots and ``info``.
        azimuth: Degrees around the vertical axis.
        elevation: Degrees; negative looks down.
        distance: Metres from ``lookat``.
        lookat: World point the camera looks at.
    """

    name: str
    azimuth: float
    elevation: float
    distance: float
    lookat: tuple[float, float, float]


@dataclass(frozen=True)
class CurriculumStage:
    """One level of the reverse curriculum.

    Attributes:
        difficulty: The stage's nominal ``d`` (for plots and logs).
        d_min: Lower end of the range ``d`` is drawn from at each reset.
        d_max: Upper end of that range.
        threshold: Rolling success rate needed to advance; ``None`` for the last, ungated stage.
        min_episodes: Episodes that must be played at this stage before it can advance.
    """

    difficulty: float
    d_min: float
    d_max: float
    threshold: float | None
    min_episodes: int

    def __post_init__(self):
        if not 0.0 <= self.d_min <= self.d_max <= 1.0:
            raise ValueError(f"stage range must satisfy 0 <= d_min <= d_max <= 1, got {self}")
