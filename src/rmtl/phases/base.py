"""The selector interface: who decides which micro-task is active.

A selector sees the raw (unnormalised) task state of every env (``TaskSpec.state_of``) and returns one micro-task index
per env. :class:`~rmtl.phases.vec_phase.VecPhaseWrapper` -- the one owner of the choice, in
training and in evaluation alike -- calls :meth:`Selector.select` once per step on the state the
worker is about to act in; that choice is shown to the worker (``"phase"`` one-hot), indexes the
prompt that scores the step's resulting frames, and is reported in ``info["rmtl/phase"]``.
Stage 1 uses the task's rule (:class:`~rmtl.phases.rule.RuleSelector`); Stage 2's learned manager
(:class:`~rmtl.phases.manager.ManagerSelector`) implements the same interface.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Selector(Protocol):
    n_phases: int
    stateful: bool
    last_decision: np.ndarray
    """After :meth:`select`: per env, whether this choice was a new decision (not a held one)."""
    last_logp: np.ndarray
    """After :meth:`select`: log-probability of each env's choice (0 for a deterministic rule)."""

    def reset(self, n_envs: int) -> None:
        """Forget all per-env state (a new vec env)."""

    def select(self, states: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """Active micro-task per env for task states ``(n, S)``; may keep per-env state."""

    def peek(self, states: np.ndarray, env_idx: np.ndarray) -> np.ndarray:
        """The choice for terminal ``states`` of envs ``env_idx``, changing no state (a stateful
        selector answers with its held choice)."""

    def get_episode_state(self) -> dict:
        """Per-env state of the episodes in flight (held choices, hold counters)."""

    def set_episode_state(self, state: dict) -> None:
        """Restore :meth:`get_episode_state`."""

    def state_dict(self) -> dict:
        """Run-level state needed to resume (parameters, RNG)."""

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
