"""Reward terms on one interface: micro-task VLM, single-prompt VLM, dense, sparse, oracle.

A term maps one step of the whole vec env (:class:`StepBatch`) to a raw reward per env plus named
diagnostics. :class:`~rmtl.rewards.vec_reward.VecRewardWrapper` then shapes it (VLM terms only)
and adds the success bonus.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class StepFactsMissing(KeyError):
    """A task read a step fact that the step record does not hold."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0])


class _Facts(dict):
    def __missing__(self, name):
        raise StepFactsMissing(
            f"this step record has no fact {name!r} (it holds {sorted(self) or 'none'}): the "
            "task must declare it in scene.facts and its env class report it"
        )


@dataclass
class StepBatch:
    """One vec-env step, as the reward sees it.

    Attributes:
        states: ``(n, S)`` raw task states *after* the step (terminal states for finished envs).
        phases: ``(n,)`` active micro-task of the step (chosen on the state before it).
        frames: ``(n, V, H, W, 3)`` uint8 frames of the resulting states, or None.
        facts: The task's declared step facts (``scene.facts``), each stacked over the ``n``
            envs (:func:`gather_facts`); the Fetch scene's: ``rest_height`` ``(n,)``,
            ``grasped`` ``(n,)`` both fingers touching the object, ``object_start`` ``(n, 3)``.
    """

    states: np.ndarray
    phases: np.ndarray
    frames: np.ndarray | None
    facts: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.facts = _Facts(self.facts)


def gather_facts(names: Sequence[str], infos: Sequence[Mapping]) -> dict[str, np.ndarray]:
    """The step facts ``names`` (a task's ``scene.facts``) stacked over the envs' ``infos``
    (``info["rmtl/<name>"]``, as :class:`~rmtl.envs.task_env.TaskEnv` puts them)."""
    out = {}
    for name in names:
        try:
            out[name] = np.asarray([info[f"rmtl/{name}"] for info in infos])
        except KeyError:
            raise StepFactsMissing(
                f"the step's info has no 'rmtl/{name}': the task declares the fact {name!r} "
                "(scene.facts) but its env class does not report it"
            ) from None
    return out


class RewardTerm(Protocol):
    needs_frames: bool
    shaped: bool
    privileged: bool
    score_all: bool
    """When set, ``extras["all_phases"]`` holds the ``(n, K)`` raw reward under every micro-task
    (Stage 2's choice-invariant segment return reads the rule's column)."""

    def __call__(self, batch: StepBatch) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...


def _all_phases(values: np.ndarray, n_phases: int) -> np.ndarray:
    """``(n,)`` -> ``(n, K)``: a reward that does not depend on the micro-task."""
    return np.repeat(np.asarray(values)[:, None], n_phases, axis=1)


class SparseTerm:
    """Zero every step; only the success bonus pays."""

    needs_frames, shaped, privileged, score_all = False, False, False, False

    def __init__(self, task):
        if task is None:
            raise TypeError(f"{type(self).__name__} needs its task spec")
        self.task = task

    def __call__(self, batch: StepBatch):
        r = np.zeros(len(batch.states))
        return r, ({"all_phases": _all_phases(r, self.task.n_phases)} if self.score_all else {})


class DenseTerm(SparseTerm):
    """The paper's dense reference: minus the task's dense distance (lift: ||gripper - object||;
    privileged state)."""

    needs_frames, shaped, privileged, score_all = False, False, True, False

    def __call__(self, batch: StepBatch):
        d = self.task.dense(batch)
        extras = {"distance": d}
        if self.score_all:
            extras["all_phases"] = _all_phases(-d, self.task.n_phases)
        return -d, extras


def oracle_progress(batch: StepBatch, task) -> tuple[np.ndarray, np.ndarray]:
    """Per-env progress in [0, 1] within its active micro-task, and every micro-task's ``(n, K)``
    (the task's privileged progress)."""
    every = np.asarray(task.progress(batch))
    return every[np.arange(len(every)), batch.phases], every


class OracleTerm(SparseTerm):
    """PRIVILEGED banded per-micro-task geometric reward (reads simulator state).

    Micro-task k's privileged progress (the task's ``progress``) mapped into its band
    ``oracle_bands[k]``; the bands rise in micro-task order, so moving on never lowers the reward.
    For the lift task: approach -- progress to a point 5 cm above the cube, in [-1, -0.6]; align
    -- to the grasp pose with open fingers, in [-0.6, -0.3]; grasp -- fingers closed on the cube,
    the grip centred on it, and lift height (counted only while centred), in [-0.3, 0]. It is
    the upper bound of what per-micro-task rewards can give, and shows the RL machinery (PPO,
    curriculum, rule, termination) learns; it is not a VLM method.
    """

    needs_frames, shaped, privileged, score_all = False, False, True, False

    def __call__(self, batch: StepBatch):
        progress, every = oracle_progress(batch, self.task)
        bands = self.task.oracle_bands
        lo = np.array([b[0] for b in bands])
        hi = np.array([b[1] for b in bands])
        extras = {"progress": progress}
        if self.score_all:
            extras["all_phases"] = lo + (hi - lo) * every
        return lo[batch.phases] + (hi - lo)[batch.phases] * progress, extras


class VLMTerm:
    """The VLM reward: per-view projection scores of the active prompt, mean over views.

    Args:
        reward_model: A :class:`rmtl.vlm.reward_model.VLMRewardModel`.
        single_prompt: Score the global prompt for every env (baseline) instead of the active
            micro-task's.
        render: Whether the envs render frames (the surrogate embeds state; it renders only when
            asked to, for timing).
    """

    shaped, score_all = True, False

    def __init__(
        self,
        reward_model,
        single_prompt: bool = False,
        render: bool | None = None,
        n_phases: int | None = None,
    ):
        self.model = reward_model
        # K of the task (the micro-task prompts; a single-prompt model has one target)
        self.n_phases = int(n_phases if n_phases is not None else len(reward_model.prompts))
        self.single_prompt = single_prompt
        self.privileged = bool(getattr(reward_model.embedder, "privileged", False))
        self.needs_frames = (not reward_model.from_states) if render is None else bool(render)

    def __call__(self, batch: StepBatch):
        idx = np.zeros_like(batch.phases) if self.single_prompt else batch.phases
        emb = self.model.embed_batch(batch)
        per_view = self.model.score_embeddings(emb, idx)
        extras = {"per_view": per_view}
        if self.score_all:  # the other prompts on the same embeddings (no second VLM pass)
            extras["all_phases"] = np.stack(
                [
                    self.model.score_embeddings(
                        emb, np.full_like(idx, 0 if self.single_prompt else k)
                    ).mean(axis=1)
                    for k in range(self.n_phases)
                ],
                axis=1,
            )
        return per_view.mean(axis=1), extras
