"""The batched reward ``VecEnvWrapper``: frames -> VLM -> shaping, under the acted micro-task.

Placement: ``SubprocVecEnv -> VecPhaseWrapper -> VecRewardWrapper -> VecMonitor ->
VecNormalize(obs only) -> PPO``. The micro-task is chosen by
:class:`~rmtl.phases.vec_phase.VecPhaseWrapper` (the one owner of that choice); this wrapper only
reads the acted micro-task from ``info["rmtl/phase"]``.
PPO stays vanilla. Because this wrapper sits *under* PPO, the rewards it returns are final before
SB3 adds ``gamma * V(terminal_observation)`` to truncated steps in ``collect_rollouts``
(``tests/rewards/test_bootstrap.py`` checks this against a hand-computed return).

Per step (``step_wait``):

1. pop every env's frames from ``info["rmtl/frames"]`` (rendered inside the env's own ``step``,
   before the auto-reset, so a terminal step's frames show the terminal state);
2. the resulting state of each env -- for finished envs, ``info["terminal_observation"]``, not the
   next episode's reset observation;
3. the reward term scores all envs x views in one batched pass, with the micro-task the worker
   acted under (``info["rmtl/phase"]``, chosen on the state before the step);
4. VLM terms are shaped per env; the success bonus is added after shaping;
5. finished envs get their shaping state reset.

With ``rule_reward=True`` (Stage 2's choice-invariant segment return) it also reports the raw
reward the step would have had under the distance rule's micro-task for the acted state, plus
the bonus, in ``info["rmtl/rule_reward"]``.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from rmtl.config.schema import ShapingConfig
from rmtl.phases.base import Selector
from rmtl.phases.vec_phase import VecPhaseWrapper, find_phase_wrapper
from rmtl.rewards.shaping import RewardShaper
from rmtl.rewards.terms import RewardTerm, StepBatch


class VecRewardWrapper(VecEnvWrapper):
    """Computes the learning reward for a whole vec env in one pass per step.

    Args:
        venv: A vec env with a :class:`~rmtl.phases.vec_phase.VecPhaseWrapper` in it (or, with
            ``selector`` given, the bare vec env: it is wrapped here).
        term: The reward term (VLM, dense, sparse, oracle).
        selector: If given, ``venv`` is wrapped in a ``VecPhaseWrapper`` with it.
        shaping: Shaping knobs (used only when ``term.shaped``).
        success_bonus: Added to the success step's reward, after shaping.
        rest_height: The object's resting height (None: the env's).
        rule_reward: Also report ``info["rmtl/rule_reward"]`` (see the module docstring).
    """

    def __init__(
        self,
        venv: VecEnv,
        term: RewardTerm,
        selector: Selector | None = None,
        shaping: ShapingConfig | None = None,
        success_bonus: float = 1.0,
        rest_height: float | None = None,
        rule_reward: bool = False,
    ):
        if selector is not None:
            venv = VecPhaseWrapper(venv, selector)
        super().__init__(venv)
        self.phaser = find_phase_wrapper(venv)
        if self.phaser is None:
            raise ValueError("VecRewardWrapper needs a VecPhaseWrapper below it (or a selector)")
        self.term = term
        self.single_prompt = bool(getattr(term, "single_prompt", False))
        self.rule_reward = bool(rule_reward)
        if self.rule_reward:
            term.score_all = True
        self.success_bonus = float(success_bonus)
        self.n_phases = self.phaser.n_phases
        self.shaper = (
            RewardShaper(shaping or ShapingConfig(), self.num_envs, self.n_phases)
            if term.shaped
            else None
        )
        if rest_height is None:
            rest_height = float(venv.get_attr("rest_height", [0])[0])
        self.rest_height = rest_height
        self.nonfinite_count = 0
        self._last_finite = np.full(self.num_envs, np.nan)
        self.phase_counts = np.zeros(self.n_phases, dtype=np.int64)
        self.reward_seconds = 0.0  # learner-side time in the reward term (the VLM), for profiling
        # Reward change at micro-task switches (the "cliff" when the active prompt changes):
        # (from_phase, to_phase, d_raw, d_reward) tuples, drained by the metrics callback.
        self.switches: list[tuple[int, int, float, float]] = []
        self._prev_phase = np.full(self.num_envs, -1, dtype=np.int64)
        self._prev_raw = np.zeros(self.num_envs)
        self._prev_reward = np.zeros(self.num_envs)

    @property
    def selector(self) -> Selector:
        return self.phaser.selector

    @property
    def phases(self) -> np.ndarray:
        """Active micro-task per env (for the observation the worker acts on next)."""
        return self.phaser.phases

    def reset(self):
        obs = self.venv.reset()
        if self.shaper is not None:
            self.shaper.reset()
        self._last_finite[:] = np.nan
        self._prev_phase[:] = -1
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def _clean(self, raw: np.ndarray) -> np.ndarray:
        """Non-finite scores never reach PPO: replace with the env's last finite one (or 0.5)."""
        bad = ~np.isfinite(raw)
        if bad.any():
            self.nonfinite_count += int(bad.sum())
            warnings.warn(
                f"{int(bad.sum())} non-finite reward(s) replaced ({self.nonfinite_count} so far)",
                RuntimeWarning,
                stacklevel=3,
            )
            fallback = np.where(np.isfinite(self._last_finite), self._last_finite, 0.5)
            raw = np.where(bad, fallback, raw)
        self._last_finite = np.where(np.isfinite(raw), raw, self._last_finite)
        return raw

    def _guard_final(self, rewards: np.ndarray) -> np.ndarray:
        """Nothing non-finite reaches PPO from any term (shaping, bonus): such a reward becomes 0."""
        bad = ~np.isfinite(rewards)
        if bad.any():
            self.nonfinite_count += int(bad.sum())
            warnings.warn(
                f"{int(bad.sum())} non-finite shaped reward(s) set to 0",
                RuntimeWarning,
                stacklevel=3,
            )
            rewards = np.where(bad, 0.0, rewards).astype(np.float32)
        return rewards

    def step_wait(self):
        obs, _env_reward, dones, infos = self.venv.step_wait()
        n = self.num_envs
        task = self.phaser.task
        states = task.state_of(obs)
        for i in np.flatnonzero(dones):
            states[i] = task.state_of(infos[i]["terminal_observation"])
        frames = None
        if self.term.needs_frames:
            frames = np.stack([info.pop("rmtl/frames") for info in infos])
        else:
            for info in infos:
                info.pop("rmtl/frames", None)
        success = np.array([bool(info.get("rmtl/success", False)) for info in infos])
        grasped = np.array([bool(info.get("rmtl/grasped", False)) for info in infos])
        acted_phase = np.array([info["rmtl/phase"] for info in infos], dtype=np.int64)
        batch = StepBatch(states, acted_phase, frames, self.rest_height, grasped)
        t0 = time.perf_counter()
        raw, extras = self.term(batch)
        self.reward_seconds += time.perf_counter() - t0
        raw = self._clean(np.asarray(raw, dtype=np.float64))
        rewards = np.empty(n, dtype=np.float32)
        # The shaping's micro-task: the acted one, except for a single-prompt reward, which is
        # one prompt for one task (one calibration, no switches, no carry at the rule's switches).
        shape_phase = np.zeros_like(acted_phase) if self.single_prompt else acted_phase
        if self.shaper is not None:
            for i in range(n):
                terms = self.shaper.step(i, float(raw[i]), int(shape_phase[i]))
                rewards[i] = terms["shaped"]
                infos[i]["rmtl/shaping"] = terms
        else:
            rewards[:] = raw
        rewards += self.success_bonus * success
        rewards = self._guard_final(rewards)
        if self.rule_reward:  # the step's reward under the rule's micro-task (choice-invariant)
            rule = np.array([info["rmtl/rule_phase"] for info in infos], dtype=np.int64)
            all_phases = self._clean_all(np.asarray(extras.pop("all_phases"), dtype=np.float64))
            rr = all_phases[np.arange(n), rule] + self.success_bonus * success
            for i, info in enumerate(infos):
                info["rmtl/rule_reward"] = float(rr[i])
        else:
            extras.pop("all_phases", None)
        np.add.at(self.phase_counts, acted_phase, 1)
        self._record_switches(shape_phase, raw, rewards)
        for i, info in enumerate(infos):
            info["rmtl/phase"] = int(acted_phase[i])
            info["rmtl/raw_reward"] = float(raw[i])
            info["rmtl/reward"] = float(rewards[i])
            for k, v in extras.items():
                info[f"rmtl/{k}"] = v[i]
        done_idx = np.flatnonzero(dones)
        if len(done_idx):
            if self.shaper is not None:
                for i in done_idx:
                    self.shaper.reset(int(i))
            self._last_finite[done_idx] = np.nan
            self._prev_phase[done_idx] = -1
        return obs, rewards, dones, infos

    @staticmethod
    def _clean_all(x: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(x), x, 0.0)

    def _record_switches(self, phase: np.ndarray, raw: np.ndarray, rewards: np.ndarray) -> None:
        for i in np.flatnonzero((self._prev_phase >= 0) & (phase != self._prev_phase)):
            self.switches.append(
                (
                    int(self._prev_phase[i]),
                    int(phase[i]),
                    float(raw[i] - self._prev_raw[i]),
                    float(rewards[i] - self._prev_reward[i]),
                )
            )
        self._prev_phase[:] = phase
        self._prev_raw[:] = raw
        self._prev_reward[:] = rewards

    def pop_switches(self) -> list[tuple[int, int, float, float]]:
        out, self.switches = self.switches, []
        return out

    def get_episode_state(self) -> dict:
        """The episodes in flight: every env's simulation and this wrapper's per-env state."""
        return {
            "envs": self.venv.env_method("get_state"),
            "phaser": self.phaser.get_episode_state(),
            "shaper": self.shaper.state_dict() if self.shaper is not None else None,
            "last_finite": self._last_finite.copy(),
            "prev_phase": self._prev_phase.copy(),
            "prev_raw": self._prev_raw.copy(),
            "prev_reward": self._prev_reward.copy(),
        }

    def set_episode_state(self, state: dict) -> dict[str, np.ndarray]:
        """Restore :meth:`get_episode_state`; returns the batched raw observation."""
        if len(state["envs"]) != self.num_envs:
            raise ValueError(
                f"episode state has {len(state['envs'])} envs, expected {self.num_envs}"
            )
        per_env = [
            self.venv.env_method("set_state", s, indices=[i])[0]
            for i, s in enumerate(state["envs"])
        ]
        obs = {k: np.stack([o[k] for o in per_env]) for k in per_env[0]}
        if "phaser" in state:
            self.phaser.set_episode_state(state["phaser"])
        else:  # a Stage-1 checkpoint written before the phase wrapper: the rule's last choice
            n = self.num_envs
            self.phaser.set_episode_state(
                {
                    "phase": state["phase"],
                    "decision": np.ones(n, dtype=bool),
                    "logp": np.zeros(n),
                    "state": obs["observation"],
                    "selector": {},
                }
            )
        if self.shaper is not None and state["shaper"] is not None:
            self.shaper.load_state_dict(state["shaper"])
        self._last_finite = np.asarray(state["last_finite"], dtype=np.float64)
        self._prev_phase = np.asarray(state["prev_phase"], dtype=np.int64)
        self._prev_raw = np.asarray(state["prev_raw"], dtype=np.float64)
        self._prev_reward = np.asarray(state["prev_reward"], dtype=np.float64)
        return self.phaser.write_phase(obs)

    def state_dict(self) -> dict:
        """Run-level counters (the selector's state is saved by the trainer; per-episode state:
        :meth:`get_episode_state`)."""
        calib = None if self.shaper is None else self.shaper.calibration
        return {
            "phase_counts": self.phase_counts.tolist(),
            "nonfinite_count": self.nonfinite_count,
            # run state of the calibrated shaping: per-micro-task bounds and switch offsets
            "shaping_calibration": None if calib is None else calib.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.phase_counts = np.asarray(state["phase_counts"], dtype=np.int64)
        self.nonfinite_count = int(state["nonfinite_count"])
        calib = None if self.shaper is None else self.shaper.calibration
        if calib is not None:
            saved = state.get("shaping_calibration")
            if saved is None:
                raise ValueError("the checkpoint has no shaping calibration for this shaping mode")
            calib.load_state_dict(saved)
