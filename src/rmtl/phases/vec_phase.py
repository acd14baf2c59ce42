"""The one owner of the micro-task choice: a ``VecEnvWrapper`` around the env workers.

Placement: ``vec env -> VecPhaseWrapper -> VecRewardWrapper -> RewardMonitor -> VecNormalize``. Per
step it

1. reports the micro-task the worker just acted under in ``info["rmtl/phase"]``, whether that
   choice was a new decision (``info["rmtl/decision"]``; then also the raw state it was made on,
   ``info["rmtl/decision_state"]``, and its log-probability, ``info["rmtl/logp"]``), and the
   task rule's label for that state (``info["rmtl/rule_phase"]``: BC labels, the KL anchor,
   agreement);
2. gives the terminal observation of a finished episode the selector's answer for it (the held
   choice of a stateful selector), so PPO's bootstrap value sees a consistent input;
3. asks the selector for the next micro-task on the state the worker is about to act in (the
   reset observation for finished envs) and writes the ``"phase"`` one-hot.

The reward wrapper above reads ``info["rmtl/phase"]``; evaluation runs on this same wrapper, so
training and evaluation cannot choose micro-tasks differently.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from rmtl.phases.base import Selector


def one_hot(phases: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((len(phases), k))
    out[np.arange(len(phases)), phases] = 1.0
    return out


class VecPhaseWrapper(VecEnvWrapper):
    """Asks ``selector`` for every env's micro-task and shows it to the worker.

    Args:
        venv: Vec env of a task's :class:`rmtl.envs.task_env.TaskEnv` (dict observations).
        selector: Picks the active micro-task per env.
        rule_bins: The rule's thresholds, for ``info["rmtl/rule_phase"]`` (None: the task's).
        task: The task spec (None: the selector's).
    """

    def __init__(self, venv: VecEnv, selector: Selector, rule_bins=None, task=None):
        super().__init__(venv)
        from rmtl.phases.rule import RuleSelector

        self.selector = selector
        self.task = task if task is not None else getattr(selector, "task", None)
        self.rule = RuleSelector(self.task, rule_bins)
        self.task = self.rule.task
        self.n_phases = int(selector.n_phases)
        if self.n_phases != self.task.n_phases:
            raise ValueError(
                f"selector has {self.n_phases} micro-tasks, task {self.task.name} has "
                f"{self.task.n_phases}"
            )
        self.rule_bins = self.rule.bins
        self.has_phase_obs = "phase" in getattr(self.observation_space, "spaces", {})
        self._phase = np.zeros(self.num_envs, dtype=np.int64)
        self._decision = np.ones(self.num_envs, dtype=bool)
        self._logp = np.zeros(self.num_envs)
        self._state = np.zeros((self.num_envs, self.task.state_dim))
        self.selector.reset(self.num_envs)

    @property
    def phases(self) -> np.ndarray:
        """Active micro-task per env (for the observation the worker acts on next)."""
        return self._phase.copy()

    def _choose(self, states: np.ndarray, starts: np.ndarray) -> None:
        self._state = np.array(states, dtype=np.float64, copy=True)
        self._phase = np.asarray(self.selector.select(self._state, starts), dtype=np.int64)
        self._decision = np.asarray(self.selector.last_decision, dtype=bool).copy()
        self._logp = np.asarray(self.selector.last_logp, dtype=np.float64).copy()

    def _write_phase(self, obs: dict) -> None:
        if self.has_phase_obs:
            obs["phase"] = one_hot(self._phase, self.n_phases)

    def reset(self):
        obs = self.venv.reset()
        self._choose(self.task.state_of(obs), np.ones(self.num_envs, dtype=bool))
        self._write_phase(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rule = self.rule.label(self._state)
        for i, info in enumerate(infos):
            info["rmtl/phase"] = int(self._phase[i])
            info["rmtl/rule_phase"] = int(rule[i])
            info["rmtl/decision"] = bool(self._decision[i])
            if self._decision[i]:
                info["rmtl/decision_state"] = self._state[i].copy()
                info["rmtl/logp"] = float(self._logp[i])
        done_idx = np.flatnonzero(dones)
        if len(done_idx) and self.has_phase_obs:
            term = np.stack(
                [self.task.state_of(infos[i]["terminal_observation"]) for i in done_idx]
            )
            term_phase = self.selector.peek(term, done_idx)
            for j, i in enumerate(done_idx):
                infos[i]["terminal_observation"]["phase"] = one_hot(
                    term_phase[j : j + 1], self.n_phases
                )[0]
        self._choose(self.task.state_of(obs), np.asarray(dones, dtype=bool))
        self._write_phase(obs)
        return obs, rewards, dones, infos

    def get_episode_state(self) -> dict:
        return {
            "phase": self._phase.copy(),
            "decision": self._decision.copy(),
            "logp": self._logp.copy(),
            "state": self._state.copy(),
            "selector": self.selector.get_episode_state(),
        }

    def set_episode_state(self, state: dict) -> None:
        self._phase = np.asarray(state["phase"], dtype=np.int64)
        self._decision = np.asarray(state["decision"], dtype=bool)
        self._logp = np.asarray(state["logp"], dtype=np.float64)
        self._state = np.asarray(state["state"], dtype=np.float64)
        self.selector.set_episode_state(state["selector"])

    def write_phase(self, obs: dict) -> dict:
        """Write the current choice into a (restored) observation."""
        self._write_phase(obs)
        return obs


def find_phase_wrapper(venv) -> VecPhaseWrapper | None:
    """The :class:`VecPhaseWrapper` inside a stack of vec-env wrappers, if any."""
    v = venv
    while v is not None:
        if isinstance(v, VecPhaseWrapper):
            return v
        v = getattr(v, "venv", None)
    return None
