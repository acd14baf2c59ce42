"""The selector interface: who decides which micro-task is active.

A selector sees the raw (unnormalised) 25-D state of every env and returns one micro-task index
per env. The reward wrapper calls :meth:`Selector.select` once per step on the state the worker is
about to act in; that choice is shown to the worker (``"phase"`` one-hot) and indexes the prompt
that scores the step's resulting frames. Stage 1 uses :class:`~rmtl.phases.rule.RuleSelector`;
Stage 2's learned manager implements the same interface.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Selector(Protocol):
    n_phases: int

    def reset(self, n_envs: int) -> None:
        """Forget all per-env state (a new vec env)."""

    def select(self, states: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """Active micro-task per env for ``states`` ``(n, 25)``; may keep per-env state."""

    def peek(self, states: np.ndarray) -> np.ndarray:
        """The choice for ``states`` without changing any state (used for terminal observations)."""

    def state_dict(self) -> dict:
        """Everything needed to resume."""

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
