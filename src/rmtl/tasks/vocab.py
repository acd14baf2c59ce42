"""The vocabulary a task is written in: plain types and the shapes of its functions, no task's
facts and no engine.

A :class:`~rmtl.tasks.base.TaskSpec` is built from these, and the engine (:mod:`rmtl.envs`)
executes them: the env runs a :class:`StartState`, passes the step's facts (a
:data:`StepContext`: the names the task's ``Scene.facts`` declares) to the task's outcome
function, applies its :class:`VisualEdits`, renders its :class:`CameraSpec` cameras and steps
its :class:`CurriculumStage` levels. They live with the tasks, which import nothing of the
engine; the engine imports them from here (``rmtl.envs.types``, ``rmtl.envs.cameras`` and
``rmtl.envs.curriculum`` keep the old names).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, TypeAlias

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
class JointStart:
    """A start state of an articulated scene: simulation ``qpos`` entries set before the episode
    (``(index, value)`` pairs; everything else at the scene's stock start)."""

    qpos: tuple[tuple[int, float], ...] = ()


StepFact: TypeAlias = float | bool | np.ndarray
"""One fact of one step beyond the task state (the Fetch scene's: ``rest_height``, ``grasped``,
``object_start``)."""

StepContext: TypeAlias = Mapping[str, StepFact]
"""What a task's outcome function reads beyond the task state of one step: the facts its
``Scene.facts`` declares, by name, as the env adapter's ``_context()`` reports them. The engine
also puts each in the step's ``info`` as ``rmtl/<name>``, and the reward gathers them (stacked over
the vec env) into :attr:`StepFacts.facts` for the task's ``progress`` and ``dense``."""

SceneFacts: TypeAlias = Mapping[str, StepFact]
"""What a start sampler reads of the built scene, as its env class reports it at reset (the Fetch
table's: ``rest_height``, the cube's resting height; a scene with nothing to say: empty)."""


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


# -- the shapes of a task's functions (Protocols: any callable of this shape serves) ------------


class StepFacts(Protocol):
    """What a task's ``progress`` and ``dense`` read of one vec-env step (the reward's
    :class:`~rmtl.rewards.terms.StepBatch` is one)."""

    states: np.ndarray
    """``(n, S)`` task states after the step."""
    phases: np.ndarray
    """``(n,)`` micro-task of the step."""
    facts: Mapping[str, np.ndarray]
    """The task's declared step facts, each stacked over the ``n`` envs (``(n,)`` or ``(n, ...)``;
    the Fetch scene's ``facts["grasped"]``: both fingers touch the object)."""


class Rule(Protocol):
    """``rule(states (n, S), bins) -> (n,)`` int micro-task per state."""

    def __call__(self, states: np.ndarray, bins: tuple[float, ...], /) -> np.ndarray: ...


class BinsCheck(Protocol):
    """``check_bins(bins)`` -> an error message, or None if the rule's thresholds are usable."""

    def __call__(self, bins: tuple[float, ...], /) -> str | None: ...


class ReportFeatures(Protocol):
    """``features(states (n, S), facts)`` -> ``[(label, (n,) values), ...]`` (``facts``: the
    task's declared step facts of those states, each stacked to ``(n, ...)``)."""

    def __call__(
        self, states: np.ndarray, facts: Mapping[str, np.ndarray], /
    ) -> list[tuple[str, np.ndarray]]: ...


class Outcomes(Protocol):
    """``outcomes(state (S,), ctx)`` -> this step's flags and measurements (``"success"`` among
    them)."""

    def __call__(self, state: np.ndarray, ctx: StepContext, /) -> dict[str, bool | float]: ...


class StartSampler(Protocol):
    """``sample_start(rng, d, scene)`` -> a start state at difficulty ``d`` (the kind the task's
    env class executes: a Fetch scene's :class:`StartState`, a :class:`JointStart`); ``scene`` is
    the built scene's :data:`SceneFacts`."""

    def __call__(
        self, rng: np.random.Generator, d: float, scene: SceneFacts, /
    ) -> StartState | JointStart: ...


class Progress(Protocol):
    """``progress(step)`` -> ``(n, K)`` privileged progress in [0, 1] per micro-task (or, for
    ``dense``, ``(n,)`` the dense reference's distance)."""

    def __call__(self, step: StepFacts, /) -> np.ndarray: ...
