"""Reward terms on one interface: micro-task VLM, single-prompt VLM, dense, sparse, oracle.

A term maps one step of the whole vec env (:class:`StepBatch`) to a raw reward per env plus named
diagnostics. :class:`~rmtl.rewards.vec_reward.VecRewardWrapper` then shapes it (VLM terms only)
and adds the success bonus.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rmtl.phases.rule import (
    ALIGN,
    APPROACH,
    FINGERS,
    GRASP,
    N_PHASES,
    OBJECT_POS,
    OBJECT_REL_POS,
)


@dataclass
class StepBatch:
    """One vec-env step, as the reward sees it.

    Attributes:
        states: ``(n, 25)`` raw states *after* the step (terminal states for finished envs).
        phases: ``(n,)`` active micro-task of the step (chosen on the state before it).
        frames: ``(n, V, H, W, 3)`` uint8 frames of the resulting states, or None.
        rest_height: Table height of the cube's centre at rest.
        grasped: ``(n,)`` both fingers touching the cube.
    """

    states: np.ndarray
    phases: np.ndarray
    frames: np.ndarray | None
    rest_height: float
    grasped: np.ndarray


class RewardTerm(Protocol):
    needs_frames: bool
    shaped: bool
    privileged: bool
    score_all: bool
    """When set, ``extras["all_phases"]`` holds the ``(n, K)`` raw reward under every micro-task
    (Stage 2's choice-invariant segment return reads the rule's column)."""

    def __call__(self, batch: StepBatch) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...


class SparseTerm:
    """Zero every step; only the success bonus pays."""

    needs_frames, shaped, privileged, score_all = False, False, False, False

    def __call__(self, batch: StepBatch):
        r = np.zeros(len(batch.states))
        return r, ({"all_phases": np.zeros((len(r), N_PHASES))} if self.score_all else {})


class DenseTerm:
    """The paper's dense reference: -||gripper - object|| (privileged state)."""

    needs_frames, shaped, privileged, score_all = False, False, True, False

    def __call__(self, batch: StepBatch):
        d = np.linalg.norm(batch.states[:, OBJECT_REL_POS], axis=-1)
        extras = {"distance": d}
        if self.score_all:
            extras["all_phases"] = np.repeat(-d[:, None], N_PHASES, axis=1)
        return -d, extras


# Bands keep the oracle from dropping when the active micro-task advances: every align reward is
# above every approach reward, and every grasp reward above every align one. Unbanded terms each in
# [-1, 0] made align pay worse than approach and the agent fled the cube (0% at 150k steps).
ORACLE_BANDS = {APPROACH: (-1.0, -0.6), ALIGN: (-0.6, -0.3), GRASP: (-0.3, 0.0)}
APPROACH_HEIGHT = 0.05  # approach aims 5 cm above the cube centre
APPROACH_SCALE = 0.5  # metres over which approach progress goes from 0 to 1
ALIGN_SCALE = 0.15
LIFT_SCALE = 0.05
CENTRE_TOL = 0.025  # the success distance
FINGER_OPEN = 0.05


def oracle_progress(batch: StepBatch) -> tuple[np.ndarray, np.ndarray]:
    """Per-env progress in [0, 1] within its active micro-task, and the micro-task's terms."""
    s = batch.states
    obj = s[:, OBJECT_POS]
    rel = s[:, OBJECT_REL_POS]  # object - gripper
    grip = obj - rel
    above = obj + np.array([0.0, 0.0, APPROACH_HEIGHT])
    p_approach = 1.0 - np.clip(np.linalg.norm(grip - above, axis=-1) / APPROACH_SCALE, 0, 1)
    opening = np.clip(s[:, FINGERS].sum(-1) / (2 * FINGER_OPEN), 0, 1)
    p_align = (
        0.7 * (1.0 - np.clip(np.linalg.norm(rel, axis=-1) / ALIGN_SCALE, 0, 1)) + 0.3 * opening
    )
    lift = np.clip((obj[:, 2] - batch.rest_height) / LIFT_SCALE, 0, 1)
    # Success needs the grip site within 2.5 cm of the cube centre while lifted; an ungated lift
    # term let the worker lift cubes pinched at an edge (3-4 cm off) forever without succeeding.
    centred = np.clip((2 * CENTRE_TOL - np.linalg.norm(rel, axis=-1)) / CENTRE_TOL, 0, 1)
    p_grasp = 0.3 * batch.grasped.astype(float) + 0.2 * centred + 0.5 * lift * centred
    progress = np.choose(batch.phases, [p_approach, p_align, p_grasp])
    return progress, np.stack([p_approach, p_align, p_grasp], axis=1)


class OracleTerm:
    """PRIVILEGED banded per-micro-task geometric reward (reads simulator state).

    approach: progress to a point 5 cm above the cube, in [-1, -0.6]; align: progress to the grasp
    pose with open fingers, in [-0.6, -0.3]; grasp: fingers closed on the cube, the grip centred on
    it, and lift height (counted only while centred), in [-0.3, 0]. It is the upper bound of what per-micro-task rewards can give, and shows the RL
    machinery (PPO, curriculum, rule, termination) learns; it is not a VLM method.
    """

    needs_frames, shaped, privileged, score_all = False, False, True, False

    def __call__(self, batch: StepBatch):
        progress, every = oracle_progress(batch)
        lo = np.array([ORACLE_BANDS[p][0] for p in range(len(ORACLE_BANDS))])
        hi = np.array([ORACLE_BANDS[p][1] for p in range(len(ORACLE_BANDS))])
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

    def __init__(self, reward_model, single_prompt: bool = False, render: bool | None = None):
        self.model = reward_model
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
                    for k in range(N_PHASES)
                ],
                axis=1,
            )
        return per_view.mean(axis=1), extras
