"""The batched reward ``VecEnvWrapper``: frames -> VLM -> shaping, under the acted micro-task.

Placement: ``SubprocVecEnv -> VecPhaseWrapper -> VecRewardWrapper -> RewardMonitor ->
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

Overlapped scoring (``vlm.overlap: true``): PPO needs a step's reward only when the rollout ends,
so the VLM need not hold the envs up. ``step_wait`` then gathers everything of the step that
needs no score (states, frames -- a view of the shared frame ring --, success, the acted
micro-task), hands the reward term to one background scorer thread and returns placeholder
rewards of 0 at once; the envs step on while the VLM scores. Steps are *finished* (steps 4-5
above, then the listeners) strictly in step order, all envs of a step together -- exactly the
order of the synchronous path, so the shaping's per-env and run-level state evolves identically.
At most ``overlap_depth`` steps are in flight. :meth:`drain` finishes them all; it runs before
PPO computes returns (``rmtl.rewards.buffer.DeferredRewardBuffer`` then adds each final reward to
the placeholder plus SB3's truncation bootstrap, the same float32 sum as the synchronous
``reward + gamma * V``), before a checkpoint, and before anything reads or resets this wrapper's
state. Whatever reads rewards during a rollout (episode returns, the metrics row, Stage 2's
segment returns) registers in :attr:`listeners` and is called once per step with the final
rewards, on both paths. Same seed, either path: bit-identical rewards, metrics rows and policy
parameters (``tests/rewards/test_overlap.py``).
"""

from __future__ import annotations

import time
import warnings
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from rmtl.config.schema import ShapingConfig
from rmtl.phases.base import Selector
from rmtl.phases.vec_phase import VecPhaseWrapper, find_phase_wrapper
from rmtl.rewards.overlap import OverlappedScorer
from rmtl.rewards.shaping import RewardShaper, shaping_phases, shaping_tasks
from rmtl.rewards.terms import RewardTerm, StepBatch, gather_facts


def shape_rewards(
    shaper: RewardShaper | None,
    raw: np.ndarray,
    phases: np.ndarray,
    success: np.ndarray,
    success_bonus: float,
) -> tuple[np.ndarray, list[dict] | None]:
    """One step's float32 rewards of ``n`` envs: each env's raw score shaped under its
    micro-task (or the raw score, without a shaper), plus the success bonus after shaping;
    and the shaping's terms per env. ``rmtl train`` and :mod:`rmtl.reward`'s wrappers both
    reward through here, so the same scores and micro-tasks give the same rewards, bit for bit."""
    rewards = np.empty(len(raw), dtype=np.float32)
    terms = None
    if shaper is not None:
        terms = [shaper.step(i, float(r), int(k)) for i, (r, k) in enumerate(zip(raw, phases))]
        rewards[:] = [t["shaped"] for t in terms]
    else:
        rewards[:] = raw
    rewards += success_bonus * np.asarray(success)
    return rewards, terms


def clean_scores(raw: np.ndarray, last_finite: np.ndarray) -> tuple[np.ndarray, int]:
    """Non-finite scores replaced by each env's last finite one (0.5 before any): the scores
    and how many were replaced. A non-finite score never reaches the learner."""
    bad = ~np.isfinite(raw)
    if bad.any():
        raw = np.where(bad, np.where(np.isfinite(last_finite), last_finite, 0.5), raw)
    return raw, int(bad.sum())


def guard_rewards(rewards: np.ndarray) -> tuple[np.ndarray, int]:
    """Non-finite final rewards (from any term: shaping, bonus) set to 0: the float32 rewards and
    how many were set."""
    bad = ~np.isfinite(rewards)
    if bad.any():
        rewards = np.where(bad, 0.0, rewards).astype(np.float32)
    return rewards, int(bad.sum())


@dataclass
class _Step:
    """A stepped vec-env step whose reward is not final yet (what shaping needs of it)."""

    step_id: int
    batch: StepBatch
    success: np.ndarray
    acted_phase: np.ndarray
    rule: np.ndarray | None
    dones: np.ndarray
    infos: list
    future: Future | None = field(default=None, repr=False)


class VecRewardWrapper(VecEnvWrapper):
    """Computes the learning reward for a whole vec env in one pass per step.

    Args:
        venv: A vec env with a :class:`~rmtl.phases.vec_phase.VecPhaseWrapper` in it (or, with
            ``selector`` given, the bare vec env: it is wrapped here).
        term: The reward term (VLM, dense, sparse, oracle).
        selector: If given, ``venv`` is wrapped in a ``VecPhaseWrapper`` with it.
        shaping: Shaping knobs (used only when ``term.shaped``).
        success_bonus: Added to the success step's reward, after shaping.
        rule_reward: Also report ``info["rmtl/rule_reward"]`` (see the module docstring).
        overlap: Score on a background thread while the envs keep stepping (see "Overlapped
            scoring" in the module docstring); rewards, ``info`` and every listener are final
            after :meth:`drain`, bit-identical to the synchronous path.
        overlap_depth: Steps in flight at most (overlapped scoring).
        frame_ring: The :class:`~rmtl.envs.frames.FrameRing` the envs render into (None: frames
            come in ``info["rmtl/frames"]``).
    """

    def __init__(
        self,
        venv: VecEnv,
        term: RewardTerm,
        selector: Selector | None = None,
        shaping: ShapingConfig | None = None,
        success_bonus: float = 1.0,
        rule_reward: bool = False,
        overlap: bool = False,
        overlap_depth: int = 2,
        frame_ring=None,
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
        shaped_k = shaping_tasks(self.n_phases, self.single_prompt)
        self.shaper = (
            RewardShaper(shaping or ShapingConfig(), self.num_envs, shaped_k)
            if term.shaped
            else None
        )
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
        # called with (rewards, dones, infos) of every step once its reward is final, in step
        # order: what reads rewards during a rollout (episode returns, metrics, Stage 2's segment
        # returns) listens here, so it reads final rewards on both paths
        self.listeners: list = []
        self.frame_ring = frame_ring
        if frame_ring is not None and frame_ring.slots < overlap_depth + 2:
            raise ValueError(f"a frame ring of {frame_ring.slots} slots holds < depth + 2 steps")
        self.step_id = 0
        self.overlap_depth = max(1, int(overlap_depth))
        self._scorer = (
            OverlappedScorer(self._score, self._finish, self.overlap_depth) if overlap else None
        )

    @property
    def overlapped(self) -> bool:
        """Whether rewards are scored in the background (placeholders at step time)."""
        return self._scorer is not None

    @property
    def wait_seconds(self) -> float:
        """Learner time spent waiting for overlapped scores (0 synchronously)."""
        return self._scorer.wait_seconds if self._scorer is not None else 0.0

    @property
    def deferred_steps(self) -> int:
        """Steps returned to the learner while their score was still running."""
        return self._scorer.deferred_steps if self._scorer is not None else 0

    @property
    def selector(self) -> Selector:
        return self.phaser.selector

    @property
    def phases(self) -> np.ndarray:
        """Active micro-task per env (for the observation the worker acts on next)."""
        return self.phaser.phases

    def reset(self):
        self.drain()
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
        raw, bad = clean_scores(raw, self._last_finite)
        if bad:
            self.nonfinite_count += bad
            warnings.warn(
                f"{bad} non-finite reward(s) replaced ({self.nonfinite_count} so far)",
                RuntimeWarning,
                stacklevel=3,
            )
        self._last_finite = raw.copy()
        return raw

    def _guard_final(self, rewards: np.ndarray) -> np.ndarray:
        """Nothing non-finite reaches PPO from any term (shaping, bonus): such a reward becomes 0."""
        rewards, bad = guard_rewards(rewards)
        if bad:
            self.nonfinite_count += bad
            warnings.warn(
                f"{bad} non-finite shaped reward(s) set to 0", RuntimeWarning, stacklevel=3
            )
        return rewards

    # -- one step: gather at step time, score (now or in the background), finish in step order --
    def step_wait(self):
        obs, _env_reward, dones, infos = self.venv.step_wait()
        self.step_id += 1
        step = self._gather(obs, dones, infos)
        if self._scorer is None:
            rewards = self._finish(step, *self._score(step.batch))
            return obs, rewards, dones, infos
        # finishes what is scored already; never holds more than `depth` steps (the ring's slots)
        self._scorer.submit(step)
        # placeholders: PPO's buffer gets the final rewards before it computes returns
        # (DeferredRewardBuffer); the truncation bootstrap SB3 adds to them is additive
        return obs, np.zeros(self.num_envs, dtype=np.float32), dones, infos

    def _gather(self, obs, dones, infos) -> _Step:
        """Everything of a step that does not need the VLM's score, read at step time."""
        task = self.phaser.task
        states = task.state_of(obs)
        for i in np.flatnonzero(dones):
            states[i] = task.state_of(infos[i]["terminal_observation"])
        frames = None
        if self.term.needs_frames:
            if self.frame_ring is not None:
                frames = self.frame_ring.read([info.pop("rmtl/frame_slot") for info in infos])
            else:
                frames = np.stack([info.pop("rmtl/frames") for info in infos])
        else:
            for info in infos:
                info.pop("rmtl/frames", None)
                info.pop("rmtl/frame_slot", None)
        success = np.array([bool(info.get("rmtl/success", False)) for info in infos])
        acted_phase = np.array([info["rmtl/phase"] for info in infos], dtype=np.int64)
        rule = None
        if self.rule_reward:
            rule = np.array([info["rmtl/rule_phase"] for info in infos], dtype=np.int64)
        batch = StepBatch(states, acted_phase, frames, gather_facts(task.facts, infos))
        return _Step(self.step_id, batch, success, acted_phase, rule, np.array(dones), infos)

    def _score(self, batch: StepBatch):
        """The reward term on one step (on the scorer thread when overlapped)."""
        t0 = time.perf_counter()
        out = self.term(batch)
        self.reward_seconds += time.perf_counter() - t0
        return out

    def drain(self) -> None:
        """Finish every step in flight (in step order): rewards, infos, shaping state and the
        listeners are then what the synchronous path would have made of them."""
        if self._scorer is not None:
            self._scorer.drain()

    def final_rewards(self, step_ids) -> np.ndarray:
        """The final ``(len(step_ids), n_envs)`` rewards of finished steps (overlapped scoring;
        each is handed out once, and older ones are dropped: an interrupted rollout's)."""
        return self._scorer.final_rewards(step_ids)

    def _finish(self, step: _Step, raw, extras) -> np.ndarray:
        """Shaping, bonus and ``info`` for one scored step, in step order per env."""
        n = self.num_envs
        infos, success, acted_phase = step.infos, step.success, step.acted_phase
        raw = self._clean(np.asarray(raw, dtype=np.float64))
        shape_phase = shaping_phases(acted_phase, self.single_prompt)
        rewards, shaping_terms = shape_rewards(
            self.shaper, raw, shape_phase, success, self.success_bonus
        )
        for i, terms in enumerate(shaping_terms or ()):
            infos[i]["rmtl/shaping"] = terms
        rewards = self._guard_final(rewards)
        if self.rule_reward:  # the step's reward under the rule's micro-task (choice-invariant)
            all_phases = self._clean_all(np.asarray(extras.pop("all_phases"), dtype=np.float64))
            rr = all_phases[np.arange(n), step.rule] + self.success_bonus * success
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
        done_idx = np.flatnonzero(step.dones)
        if len(done_idx):
            if self.shaper is not None:
                for i in done_idx:
                    self.shaper.reset(int(i))
            self._last_finite[done_idx] = np.nan
            self._prev_phase[done_idx] = -1
        for listener in list(self.listeners):
            listener(rewards, step.dones, infos)
        return rewards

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
        self.drain()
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
        self.drain()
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
        self.drain()
        calib = None if self.shaper is None else self.shaper.calibration
        return {
            "phase_counts": self.phase_counts.tolist(),
            "nonfinite_count": self.nonfinite_count,
            # run state of the calibrated shaping: per-micro-task bounds and switch offsets
            "shaping_calibration": None if calib is None else calib.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.drain()
        self.phase_counts = np.asarray(state["phase_counts"], dtype=np.int64)
        self.nonfinite_count = int(state["nonfinite_count"])
        calib = None if self.shaper is None else self.shaper.calibration
        if calib is not None:
            saved = state.get("shaping_calibration")
            if saved is None:
                raise ValueError("the checkpoint has no shaping calibration for this shaping mode")
            calib.load_state_dict(saved)

    def close(self) -> None:
        if self._scorer is not None:
            self._scorer.close()  # what is in flight is dropped (no checkpoint follows)
            self._scorer = None
        super().close()
        if self.frame_ring is not None:
            self.frame_ring.close()


class RewardMonitor(VecMonitor):
    """SB3's ``VecMonitor``, with episode returns summed from the *final* rewards.

    It listens to the :class:`VecRewardWrapper` below it (``reward``): with overlapped scoring
    the rewards passing through at step time are placeholders. The ``info["episode"]`` dict of a
    finished episode is made at step time (length, time, ``info_keywords``; SB3 keeps a reference
    to it) and gets its ``"r"`` when the episode's last reward is final -- before anything reads
    it (SB3 logs episode returns after the rollout, when every reward is final). Unlike
    ``VecMonitor`` it does not copy a finished env's ``info``: every reader sees one dict.
    """

    def __init__(self, reward: VecRewardWrapper, info_keywords: tuple[str, ...] = ()):
        super().__init__(reward, info_keywords=info_keywords)
        reward.listeners.append(self._on_final)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.episode_lengths += 1
        for i in np.flatnonzero(dones):
            ep = infos[i].setdefault("episode", {})
            ep["l"] = self.episode_lengths[i]
            ep["t"] = round(time.time() - self.t_start, 6)
            for key in self.info_keywords:
                ep[key] = infos[i][key]
            self.episode_count += 1
            self.episode_lengths[i] = 0
        return obs, rewards, dones, infos

    def _on_final(self, rewards, dones, infos) -> None:
        self.episode_returns += rewards
        for i in np.flatnonzero(dones):
            infos[i].setdefault("episode", {})["r"] = self.episode_returns[i]
            self.episode_returns[i] = 0
