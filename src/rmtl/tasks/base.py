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

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rmtl.tasks.vocab import (
    CameraSpec,
    CurriculumStage,
    Outcomes,
    Progress,
    Rule,
    StartSampler,
    StartState,
    StepContext,
    VisualEdits,
)

__all__ = ["Expert", "MicroTask", "StartState", "StepContext", "TaskSpec", "VisualEdits"]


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


@dataclass(frozen=True)
class TaskSpec:
    """Every fact of one task.

    Attributes:
        name: Registry key (the config's ``task``).
        title: One line for ``rmtl tasks``.
        base_env: ``module:Class`` of the gymnasium-robotics MuJoCo env the task runs on.
        env: ``module:Class`` of the rmtl env class that runs ``base_env`` for the task: a
            :class:`rmtl.envs.task_env.TaskEnv` (the Fetch tasks':
            ``rmtl.envs.fetch:FetchTaskEnv``; a robot of another family brings its own).
        state_keys: Dict observation entries concatenated (in order) into the task state.
        state_dim: Size of the task state (the manager's input).
        obs_slices: Named slices of the task state.
        micro_tasks: The chain, in order; K = its length.
        baseline_prompt: The no-progress prompt b of the projection scorer.
        single_prompt: The one global prompt of the single-prompt baseline.
        rule: ``rule(states (n, S), bins) -> (n,)`` int micro-task per state (Stage 1's selector,
            the BC labels and the KL anchor of Stage 2).
        rule_bins: Default thresholds of the rule (the config's ``selector.bins``).
        rule_text: The rule in words, with its thresholds as ``{0}``, ``{1}``, ...
        check_bins: ``check_bins(bins)`` -> an error message, or None if the thresholds are usable.
        outcomes: ``outcomes(state (S,), ctx)`` -> dict of this step's flags and measurements;
            ``"success"`` (bool) is the success condition of this step (before the streak); the
            ``outcome_keys`` are flags the evaluation reports as "ever true in the episode".
        outcome_keys: Flags (besides success) in the evaluation breakdown, easiest first.
        success_text: Success in words (``rmtl tasks``).
        success_streak: Consecutive steps the success condition must hold.
        horizon: Episode length (truncation).
        sample_start: ``sample_start(rng, d, rest_height)`` -> :class:`StartState` at
            curriculum difficulty ``d`` (0: easiest; 1: the full random draw).
        curriculum: Default reverse-curriculum stages (``rmtl.tasks.vocab.CurriculumStage``).
        progress: ``progress(batch)`` -> ``(n, K)`` privileged progress in [0, 1] of every
            micro-task (the oracle reward and the surrogate VLM read it).
        oracle_bands: Per micro-task ``(lo, hi)`` band of the banded oracle reward.
        dense: ``dense(batch)`` -> ``(n,)`` distance whose negative is the dense reference reward.
        dense_text: What ``dense`` measures, for plot labels.
        report_features: ``report_features(states, rest_height)`` -> ``[(label, values), ...]``:
            the state quantities the reward report plots the reward against.
        make_expert: ``make_expert(kind)`` -> an :class:`Expert`; ``expert`` or a failure kind.
        failure_kinds: Scripted failure variants (the reward report's failed episodes).
        cameras: The camera bank (name -> ``rmtl.envs.cameras.CameraSpec``).
        lookat: Where cameras added in a config look by default.
        default_views: The views rendered by default, in order.
        visual: Task-specific appearance edits.
        colours: One plot colour per micro-task.
    """

    name: str
    title: str
    base_env: str
    env: str
    state_keys: tuple[str, ...]
    state_dim: int
    obs_slices: Mapping[str, slice]
    micro_tasks: tuple[MicroTask, ...]
    baseline_prompt: str
    single_prompt: str
    rule: Rule
    rule_bins: tuple[float, ...]
    rule_text: str
    check_bins: Callable[[tuple[float, ...]], str | None]
    outcomes: Outcomes
    outcome_keys: tuple[str, ...]
    success_text: str
    success_streak: int
    horizon: int
    sample_start: StartSampler
    curriculum: tuple[CurriculumStage, ...]
    progress: Progress
    oracle_bands: tuple[tuple[float, float], ...]
    dense: Progress
    dense_text: str
    report_features: Callable[[np.ndarray, float], list[tuple[str, np.ndarray]]]
    make_expert: Callable[[str], Expert]
    failure_kinds: tuple[str, ...]
    cameras: Mapping[str, CameraSpec]
    lookat: tuple[float, float, float]
    default_views: tuple[str, ...]
    visual: VisualEdits = field(default_factory=VisualEdits)
    colours: tuple[str, ...] = ("#dbe9f6", "#fde7c8", "#f6d5d5", "#d9f0d3", "#e8dcf2", "#f2f2c4")

    def __post_init__(self):
        k = len(self.micro_tasks)
        if k < 1:
            raise ValueError(f"task {self.name}: at least one micro-task")
        for what in ("base_env", "env"):
            module, _, cls = getattr(self, what).partition(":")
            if not module or not cls:
                raise ValueError(f"task {self.name}: {what} must be 'module:Class'")
        if len(self.oracle_bands) != k:
            raise ValueError(f"task {self.name}: one oracle band per micro-task ({k})")
        if len({m.name for m in self.micro_tasks}) != k:
            raise ValueError(f"task {self.name}: micro-task names must differ")
        if len(self.colours) < k:
            raise ValueError(f"task {self.name}: one colour per micro-task ({k})")
        if self.check_bins(tuple(self.rule_bins)) is not None:
            raise ValueError(f"task {self.name}: its own rule_bins are rejected by check_bins")
        if not self.default_views or any(v not in self.cameras for v in self.default_views):
            raise ValueError(f"task {self.name}: default_views must name cameras of the bank")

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
