"""Stage 1's selector: the task's rule picks the active micro-task from the state."""

from __future__ import annotations

import numpy as np


class RuleSelector:
    """A task's rule (:attr:`~rmtl.tasks.base.TaskSpec.rule`) as a
    :class:`~rmtl.phases.base.Selector` (stateless).

    Args:
        task: The task spec (required: a missing task is an error, never a silent lift).
        bins: The rule's thresholds (None: the task's).
    """

    stateful = False

    def __init__(self, task, bins: tuple[float, ...] | None = None):
        if task is None:
            raise TypeError("RuleSelector needs its task spec (rmtl.tasks.get_task(name))")
        self.task = task
        self.n_phases = self.task.n_phases
        self.bins = tuple(bins if bins is not None else self.task.rule_bins)

    def reset(self, n_envs: int) -> None:
        self.last_decision = np.ones(n_envs, dtype=bool)
        self.last_logp = np.zeros(n_envs)

    def label(self, states: np.ndarray) -> np.ndarray:
        """The rule's micro-task for each of ``states`` ``(n, S)``."""
        return np.asarray(self.task.rule(np.asarray(states), self.bins), dtype=np.int64)

    def select(self, states: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        # every step is a decision, taken with probability 1
        self.last_decision = np.ones(len(states), dtype=bool)
        self.last_logp = np.zeros(len(states))
        return self.label(states)

    def peek(self, states: np.ndarray, env_idx: np.ndarray) -> np.ndarray:
        return self.label(states)

    def get_episode_state(self) -> dict:
        return {}

    def set_episode_state(self, state: dict) -> None:
        pass

    def state_dict(self) -> dict:
        return {"bins": list(self.bins)}

    def load_state_dict(self, state: dict) -> None:
        self.bins = tuple(state["bins"])
