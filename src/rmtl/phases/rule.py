"""Stage 1's distance rule: gripper-object distance bins pick the active micro-task."""

from __future__ import annotations

import numpy as np

APPROACH, ALIGN, GRASP = 0, 1, 2
PHASE_NAMES = ("approach", "align", "grasp")
N_PHASES = len(PHASE_NAMES)  # the Fetch lift task's micro-tasks

# Indices into FetchPickAndPlace's 25-D observation.
GRIP_POS = slice(0, 3)
OBJECT_POS = slice(3, 6)
OBJECT_REL_POS = slice(6, 9)  # object - gripper
FINGERS = slice(9, 11)


def phase_names(k: int) -> tuple[str, ...]:
    """Names of ``k`` micro-tasks: the Fetch lift task's, or ``phase0 ... phase{k-1}``."""
    return PHASE_NAMES if k == len(PHASE_NAMES) else tuple(f"phase{i}" for i in range(k))


def gripper_object_distance(states: np.ndarray) -> np.ndarray:
    """``||object - gripper||`` for ``(n, 25)`` states."""
    return np.linalg.norm(np.asarray(states)[..., OBJECT_REL_POS], axis=-1)


def rule_phase(distance: np.ndarray, bins: tuple[float, float] = (0.04, 0.15)) -> np.ndarray:
    """(0, a] -> grasp, (a, b] -> align, (b, inf) -> approach (a distance of exactly 0 is grasp)."""
    a, b = bins
    d = np.asarray(distance)
    return np.where(d <= a, GRASP, np.where(d <= b, ALIGN, APPROACH)).astype(np.int64)


class RuleSelector:
    """The distance rule as a :class:`~rmtl.phases.base.Selector` (stateless)."""

    n_phases = N_PHASES
    stateful = False

    def __init__(self, bins: tuple[float, float] = (0.04, 0.15)):
        self.bins = tuple(bins)

    def reset(self, n_envs: int) -> None:
        self.last_decision = np.ones(n_envs, dtype=bool)
        self.last_logp = np.zeros(n_envs)

    def select(self, states: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        # every step is a decision, taken with probability 1
        self.last_decision = np.ones(len(states), dtype=bool)
        self.last_logp = np.zeros(len(states))
        return rule_phase(gripper_object_distance(states), self.bins)

    def peek(self, states: np.ndarray, env_idx: np.ndarray) -> np.ndarray:
        return rule_phase(gripper_object_distance(states), self.bins)

    def get_episode_state(self) -> dict:
        return {}

    def set_episode_state(self, state: dict) -> None:
        pass

    def state_dict(self) -> dict:
        return {"bins": list(self.bins)}

    def load_state_dict(self, state: dict) -> None:
        self.bins = tuple(state["bins"])
