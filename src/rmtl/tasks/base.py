"""What a task is: every fact of one manipulation task, as data and small pure functions.

A :class:`TaskSpec` is the only place a task's facts live. The rest of the package reads them from
the spec of the config's ``task`` (:func:`rmtl.tasks.get_task`) and knows none of them itself: no
observation index, no micro-task count, no threshold. The generic pieces a spec is built on --
the types it is written in (start state, step context, visual edits, camera, curriculum stage) --
are :mod:`rmtl.tasks.vocab`, which imports nothing; the engine that executes them (the MuJoCo env
that runs a start state and reports contacts, :mod:`rmtl.envs.fetch`) imports the vocabulary, and
no task imports the engine.

The *task state* is what state-based code sees (the rule, the manager, the oracle reward, the
surrogate VLM, the evaluation outcomes): the dict observation's ``state_keys`` entries
concatenated, raw (unnormalised). ``obs_slices`` name its parts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rmtl.tasks.vocab import (
    BinsCheck,
    CameraSpec,
    CurriculumStage,
    Outcomes,
    Progress,
    ReportFeatures,
    Rule,
    SceneFacts,
    StartSampler,
    StartState,
    StepContext,
    VisualEdits,
)

__all__ = [
    "Chain",
    "Expert",
    "MicroTask",
    "Privileged",
    "Report",
    "RuleSpec",
    "Scene",
    "SceneFacts",
    "StartState",
    "Starts",
    "StepContext",
    "Success",
    "TaskSpec",
    "VisualEdits",
]


@dataclass(frozen=True)
class MicroTask:
    """One micro-task of a task's chain.

    Attributes:
        name: Short name (``approach``); used in logs, tables and plots.
        prompt: The VLM target prompt scored while this micro-task is active.
        description: One line on what it asks of the robot (``rmtl tasks``).
    """

    name: str
    prompt: str
    description: str = ""


class Expert(Protocol):
    """A scripted policy with known phases (reward report, ``rmtl score``, ``rmtl render``)."""

    phase: int
    """Which stage of its script it is in (for plots; not the micro-task index)."""

    def reset(self) -> None: ...

    def __call__(self, obs: dict) -> np.ndarray: ...


class ExpertFactory(Protocol):
    """``make_expert(kind)`` -> an :class:`Expert`: ``"expert"`` or one of the failure kinds."""

    def __call__(self, kind: str, /) -> Expert: ...


DEFAULT_COLOURS = ("#dbe9f6", "#fde7c8", "#f6d5d5", "#d9f0d3", "#e8dcf2", "#f2f2c4")


# -- the records a task is made of ---------------------------------------------------------------
# what the engine itself puts in a step's info (``rmtl/<name>``): no task fact may take these names
_ENGINE_INFO = frozenset(
    {
        "success", "phase", "difficulty", "curriculum_stage", "frames", "frame_slot",
        "rule_phase", "decision", "decision_state", "shaping", "rule_reward", "raw_reward",
        "per_view", "episode", "reward", "logp", "env_reward",
    }
)  # fmt: skip


@dataclass(frozen=True)
class Scene:
    """Where the task runs and what its state is.

    Attributes:
        base_env: ``module:Class`` of the simulation env the task runs on (gymnasium-robotics).
        env: ``module:Class`` of the rmtl env class that runs ``base_env`` for the task: a
            :class:`rmtl.envs.task_env.TaskEnv` (the Fetch tasks': ``rmtl.envs.fetch:FetchTaskEnv``;
            a robot of another family brings its own).
        state_keys: Dict observation entries concatenated (in order) into the task state.
        state_dim: Size of the task state (the manager's input).
        obs_slices: Named slices of the task state.
        cameras: The camera bank (name -> :class:`~rmtl.tasks.vocab.CameraSpec`).
        lookat: Where cameras added in a config look by default.
        default_views: The views rendered by default, in order.
        visual: Task-specific appearance edits.
        facts: The names of the step facts beyond the task state that the env class reports
            each step (its ``_context()``), that the task's outcomes, progress, dense reference
            and report features read (the Fetch scene's: ``rest_height``, ``grasped``,
            ``object_start``; none for a scene whose state says everything). Each is in the
            step's ``info`` as ``rmtl/<name>``.
    """

    base_env: str
    env: str
    state_keys: tuple[str, ...]
    state_dim: int
    obs_slices: Mapping[str, slice]
    cameras: Mapping[str, CameraSpec]
    lookat: tuple[float, float, float]
    default_views: tuple[str, ...]
    visual: VisualEdits = field(default_factory=VisualEdits)
    facts: tuple[str, ...] = ()


@dataclass(frozen=True)
class Chain:
    """The micro-tasks and the prompts the VLM scores.

    Attributes:
        micro_tasks: The chain, in order; K = its length.
        baseline_prompt: The no-progress prompt b of the projection scorer.
        single_prompt: The one global prompt of the single-prompt baseline.
        colours: One plot colour per micro-task.
    """

    micro_tasks: tuple[MicroTask, ...]
    baseline_prompt: str
    single_prompt: str
    colours: tuple[str, ...] = DEFAULT_COLOURS


@dataclass(frozen=True)
class RuleSpec:
    """Which micro-task is active: Stage 1's selector, the BC labels and the KL anchor of Stage 2.

    Attributes:
        select: ``select(states (n, S), bins) -> (n,)`` int micro-task per state.
        bins: Default thresholds (the config's ``selector.bins``; may be empty).
        text: The rule in words, with its thresholds as ``{0}``, ``{1}``, ...
        check_bins: ``check_bins(bins)`` -> an error message, or None if the thresholds are usable.

    A ``RuleSpec`` is called like its ``select``: ``task.rule(states, bins)``.
    """

    select: Rule
    bins: tuple[float, ...]
    text: str
    check_bins: BinsCheck

    def __call__(self, states: np.ndarray, bins: tuple[float, ...]) -> np.ndarray:
        return self.select(states, bins)


@dataclass(frozen=True)
class Success:
    """When an episode succeeds, and what else a step reports.

    Attributes:
        outcomes: ``outcomes(state (S,), ctx)`` -> dict of this step's flags and measurements;
            ``"success"`` (bool) is the success condition of this step (before the streak).
        outcome_keys: Flags (besides success) the evaluation reports as "ever true in the
            episode", easiest first.
        text: Success in words (``rmtl tasks``).
        streak: Consecutive steps the success condition must hold.
        horizon: Episode length (truncation).
    """

    outcomes: Outcomes
    outcome_keys: tuple[str, ...]
    text: str
    streak: int
    horizon: int


@dataclass(frozen=True)
class Starts:
    """Start states and the reverse curriculum over them.

    Attributes:
        sample: ``sample(rng, d, scene)`` -> a start state at curriculum difficulty ``d``
            (0: easiest; 1: the full random draw), of the kind the scene's env class executes.
        curriculum: Default reverse-curriculum stages.
    """

    sample: StartSampler
    curriculum: tuple[CurriculumStage, ...]


@dataclass(frozen=True)
class Privileged:
    """What only the simulator knows: the oracle's and the surrogate's progress, the dense
    reference, and the scripted policies.

    Attributes:
        progress: ``progress(batch)`` -> ``(n, K)`` privileged progress in [0, 1] of every
            micro-task (the oracle reward and the surrogate VLM read it).
        oracle_bands: Per micro-task ``(lo, hi)`` band of the banded oracle reward.
        dense: ``dense(batch)`` -> ``(n,)`` distance whose negative is the dense reference reward.
        make_expert: ``make_expert(kind)`` -> an :class:`Expert`; ``expert`` or a failure kind.
        failure_kinds: Scripted failure variants (the reward report's failed episodes).
    """

    progress: Progress
    oracle_bands: tuple[tuple[float, float], ...]
    dense: Progress
    make_expert: ExpertFactory
    failure_kinds: tuple[str, ...]


@dataclass(frozen=True)
class Report:
    """What the reward report and the plots show.

    Attributes:
        features: ``features(states, facts)`` -> ``[(label, values), ...]``: the state
            quantities the reward report plots the reward against.
        dense_text: What ``Privileged.dense`` measures, for plot labels.
    """

    features: ReportFeatures
    dense_text: str


_RECORDS = {
    "scene": Scene,
    "chain": Chain,
    "rule": RuleSpec,
    "success": Success,
    "starts": Starts,
    "privileged": Privileged,
    "report": Report,
}


@dataclass(frozen=True)
class TaskSpec:
    """Every fact of one task, in seven typed records.

    Attributes:
        name: Registry key (the config's ``task``).
        title: One line for ``rmtl tasks``.
        scene: :class:`Scene` -- env classes, task state, cameras.
        chain: :class:`Chain` -- micro-tasks and prompts.
        rule: :class:`RuleSpec` -- the micro-task rule (callable as ``task.rule(states, bins)``).
        success: :class:`Success` -- success, outcomes, horizon.
        starts: :class:`Starts` -- start states and curriculum.
        privileged: :class:`Privileged` -- progress, oracle bands, dense reference, experts.
        report: :class:`Report` -- the reward report's features and labels.

    Every field of the records reads on the spec too (``task.horizon`` is
    ``task.success.horizon``; ``task.rule_bins`` is ``task.rule.bins``): the properties below.
    """

    name: str
    title: str
    scene: Scene
    chain: Chain
    rule: RuleSpec
    success: Success
    starts: Starts
    privileged: Privileged
    report: Report

    def __post_init__(self):
        for what, cls in _RECORDS.items():
            got = getattr(self, what)
            if not isinstance(got, cls):
                raise TypeError(
                    f"task {self.name}: {what} must be a rmtl.tasks.base.{cls.__name__}, "
                    f"got {type(got).__name__}"
                )
        k = len(self.micro_tasks)
        if k < 1:
            raise ValueError(f"task {self.name}: at least one micro-task")
        for what in ("base_env", "env"):
            module, _, cls = getattr(self.scene, what).partition(":")
            if not module or not cls:
                raise ValueError(f"task {self.name}: scene.{what} must be 'module:Class'")
        if len(self.oracle_bands) != k:
            raise ValueError(f"task {self.name}: one oracle band per micro-task ({k})")
        if len({m.name for m in self.micro_tasks}) != k:
            raise ValueError(f"task {self.name}: micro-task names must differ")
        if len(self.colours) < k:
            raise ValueError(f"task {self.name}: one colour per micro-task ({k})")
        if self.check_bins(tuple(self.rule_bins)) is not None:
            raise ValueError(f"task {self.name}: its own rule.bins are rejected by check_bins")
        if not self.default_views or any(v not in self.cameras for v in self.default_views):
            raise ValueError(f"task {self.name}: default_views must name cameras of the bank")
        facts = tuple(self.facts)
        bad = [f for f in facts if not f.isidentifier() or f in _ENGINE_INFO]
        if bad or len(set(facts)) != len(facts):
            raise ValueError(
                f"task {self.name}: scene.facts must be distinct names, none of the engine's own "
                f"info entries ({', '.join(sorted(_ENGINE_INFO))}); got {facts}"
            )

    # -- the records' fields, read on the spec ------------------------------------------------
    base_env = property(lambda self: self.scene.base_env)
    env = property(lambda self: self.scene.env)
    state_keys = property(lambda self: self.scene.state_keys)
    state_dim = property(lambda self: self.scene.state_dim)
    obs_slices = property(lambda self: self.scene.obs_slices)
    cameras = property(lambda self: self.scene.cameras)
    lookat = property(lambda self: self.scene.lookat)
    default_views = property(lambda self: self.scene.default_views)
    visual = property(lambda self: self.scene.visual)
    facts = property(lambda self: self.scene.facts)
    micro_tasks = property(lambda self: self.chain.micro_tasks)
    baseline_prompt = property(lambda self: self.chain.baseline_prompt)
    single_prompt = property(lambda self: self.chain.single_prompt)
    colours = property(lambda self: self.chain.colours)
    rule_bins = property(lambda self: self.rule.bins)
    rule_text = property(lambda self: self.rule.text)
    check_bins = property(lambda self: self.rule.check_bins)
    outcomes = property(lambda self: self.success.outcomes)
    outcome_keys = property(lambda self: self.success.outcome_keys)
    success_text = property(lambda self: self.success.text)
    success_streak = property(lambda self: self.success.streak)
    horizon = property(lambda self: self.success.horizon)
    sample_start = property(lambda self: self.starts.sample)
    curriculum = property(lambda self: self.starts.curriculum)
    progress = property(lambda self: self.privileged.progress)
    oracle_bands = property(lambda self: self.privileged.oracle_bands)
    dense = property(lambda self: self.privileged.dense)
    make_expert = property(lambda self: self.privileged.make_expert)
    failure_kinds = property(lambda self: self.privileged.failure_kinds)
    report_features = property(lambda self: self.report.features)
    dense_text = property(lambda self: self.report.dense_text)

    # -- derived ----------------------------------------------------------------------------
    @property
    def n_phases(self) -> int:
        """K, the number of micro-tasks."""
        return len(self.micro_tasks)

    @property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.micro_tasks)

    @property
    def prompts(self) -> list[str]:
        return [m.prompt for m in self.micro_tasks]

    def state_of(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The task state of a (batched or single) dict observation, float64."""
        parts = [np.asarray(obs[k], dtype=np.float64) for k in self.state_keys]
        return parts[0].copy() if len(parts) == 1 else np.concatenate(parts, axis=-1)

    def part(self, states: np.ndarray, name: str) -> np.ndarray:
        """A named slice of ``states`` (``(..., S)``)."""
        return np.asarray(states)[..., self.obs_slices[name]]

    def describe_rule(self, bins: tuple[float, ...] | None = None) -> str:
        return self.rule_text.format(*(bins if bins is not None else self.rule_bins))
