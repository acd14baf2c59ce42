"""The micro-task VLM reward as wrappers for any Gymnasium env and any SB3 vec env.

Per step, as in ``rmtl train``:

1. the micro-task is chosen on the observation the agent acts on (before the step);
2. the env steps; its frames are rendered at once, inside ``step``, before anything can reset it
   (a terminal step's frames show the terminal state, never the next episode's first);
3. the frames are scored against the prompt of the micro-task acted in (mean over views);
4. the raw score is shaped per episode (``banded`` by default, a run-level calibration per
   micro-task) and the success bonus is added after shaping
   (:func:`rmtl.rewards.vec_reward.shape_rewards`, the very function ``rmtl train`` uses);
5. at an episode's end its shaping state is reset (the calibration stays).

``info`` gets ``rmtl/raw_reward`` (the raw score), ``rmtl/phase`` (the micro-task acted in),
``rmtl/per_view``, ``rmtl/reward`` (what the agent got) and ``rmtl/env_reward`` (the env's own).
``state_dict``/``load_state_dict`` carry the calibration, the episodes' shaping state and the
micro-task about to act, for checkpoints.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from rmtl.config.schema import ShapingConfig
from rmtl.reward.model import RewardModel
from rmtl.rewards.shaping import RewardShaper
from rmtl.rewards.vec_reward import clean_scores, guard_rewards, shape_rewards

__all__ = ["MicroTaskReward", "RenderInStep", "VecMicroTaskReward", "rule"]

FRAMES_KEY = "rmtl/frames"


def rule(task: str, bins: tuple[float, ...] | None = None) -> Callable[[Any], int]:
    """An rmtl task's rule as a micro-task selector on one observation of that task's
    Gymnasium env (e.g. ``rule("fetch_lift")`` on ``FetchPickAndPlace`` observations)."""
    from rmtl.tasks import get_task

    spec = get_task(task)
    b = tuple(bins if bins is not None else spec.rule_bins)

    def select(obs) -> int:
        return int(np.asarray(spec.rule(spec.state_of(obs)[None], b))[0])

    select.__name__ = f"rule_{spec.name}"
    return select


def _shaping_config(shaping) -> ShapingConfig | None:
    if shaping is None or isinstance(shaping, ShapingConfig):
        return shaping
    if isinstance(shaping, str):
        return ShapingConfig(mode=shaping)
    if isinstance(shaping, dict):
        return ShapingConfig(**shaping)
    raise TypeError(f"shaping: a mode name, a dict, a ShapingConfig or None, not {shaping!r}")


def _selector(micro_task, model: RewardModel) -> Callable[[Any], int]:
    K = model.n_micro_tasks
    if micro_task is None:
        if K != 1:
            raise ValueError(
                f"the model has {K} micro-task prompts: give micro_task= (a callable on the "
                "observation, an index, or rmtl.reward.rule('<task>'))"
            )
        micro_task = 0
    if isinstance(micro_task, (int, np.integer)):
        if not 0 <= int(micro_task) < K:
            raise ValueError(f"micro_task={micro_task} out of range [0, {K})")
        k = int(micro_task)
        return lambda obs: k
    if callable(micro_task):
        return micro_task
    raise TypeError(f"micro_task: a callable on the observation or an index, not {micro_task!r}")


def _flat_state(obs) -> np.ndarray:
    """The default state the PRIVILEGED surrogate embeds: the observation, flattened (a dict
    observation: its ``observation`` entry, else every entry in key order)."""
    if isinstance(obs, dict):
        if "observation" in obs:
            return np.asarray(obs["observation"], dtype=np.float64).ravel()
        return np.concatenate([np.asarray(obs[k], dtype=np.float64).ravel() for k in sorted(obs)])
    return np.asarray(obs, dtype=np.float64).ravel()


def _as_views(x) -> np.ndarray:
    """A camera's output -> ``(V, H, W, 3)`` uint8 (one-line errors for anything else)."""
    if isinstance(x, (list, tuple)):
        shapes = {np.asarray(v).shape for v in x}
        if len(shapes) > 1:
            raise ValueError(f"the views have different sizes {sorted(shapes)}; render them alike")
        x = np.stack([np.asarray(v) for v in x])
    x = np.asarray(x)
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4 or x.shape[-1] != 3 or x.dtype != np.uint8:
        raise ValueError(
            f"a frame must be (H, W, 3) or (V, H, W, 3) uint8 RGB, got {tuple(x.shape)} {x.dtype}"
        )
    return np.ascontiguousarray(x)  # renderers hand out flipped views (negative strides)


class _Frames:
    """Renders one env's views: its ``render()`` (rgb_array) or the user's camera callback."""

    def __init__(self, env: gym.Env, cameras):
        self.env, self.cameras = env, cameras
        if cameras is None and getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError(
                f"the env renders {getattr(env, 'render_mode', None)!r}, not rgb_array: make it "
                "with render_mode='rgb_array' or pass cameras= (a callable env -> frames)"
            )

    def __call__(self) -> np.ndarray:
        return _as_views(self.env.render() if self.cameras is None else self.cameras(self.env))


class _Core:
    """Scoring, shaping and the bonus for ``n`` envs (the wrappers' shared state)."""

    def __init__(self, model, n, shaping, success_bonus, states):
        self.model = model
        self.n = n
        self.cfg = _shaping_config(shaping)
        K = model.n_micro_tasks  # one prompt: one calibration, one band (as in rmtl train)
        self.shaper = RewardShaper(self.cfg, n, K) if self.cfg is not None else None
        self.success_bonus = float(success_bonus)
        self.states = states or _flat_state
        self.last_finite = np.full(n, np.nan)
        self.nonfinite_count = 0

    def reward(self, frames, phases, states, success) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        per_view = self.model.score_views(frames, phases, states)
        raw = per_view.mean(axis=1)
        raw, bad = clean_scores(raw, self.last_finite)  # (as in rmtl train)
        if bad:
            self.nonfinite_count += bad
            warnings.warn(f"{bad} non-finite VLM score(s) replaced", RuntimeWarning, stacklevel=3)
        self.last_finite = raw.copy()
        rewards, _ = shape_rewards(self.shaper, raw, phases, success, self.success_bonus)
        return guard_rewards(rewards)[0], raw, per_view

    def episode_end(self, i: int) -> None:
        if self.shaper is not None:
            self.shaper.reset(i)
        self.last_finite[i] = np.nan

    def state_dict(self) -> dict:
        calib = None if self.shaper is None else self.shaper.calibration
        return {
            "shaping": None if self.cfg is None else self.cfg.model_dump(),
            "episodes": None if self.shaper is None else self.shaper.state_dict(),
            "calibration": None if calib is None else calib.state_dict(),
            "last_finite": self.last_finite.tolist(),
            "nonfinite_count": self.nonfinite_count,
        }

    def load_state_dict(self, d: dict) -> None:
        mine = None if self.cfg is None else self.cfg.model_dump()
        if d["shaping"] != mine:
            raise ValueError("the saved reward state has other shaping settings than this wrapper")
        if self.shaper is not None:
            self.shaper.load_state_dict(d["episodes"])
            if self.shaper.calibration is not None:
                self.shaper.calibration.load_state_dict(d["calibration"])
        self.last_finite = np.asarray(d["last_finite"], dtype=np.float64)
        self.nonfinite_count = int(d["nonfinite_count"])


def _fill_info(info: dict, phase, raw, per_view, reward, env_reward) -> None:
    info["rmtl/phase"] = int(phase)
    info["rmtl/raw_reward"] = float(raw)
    info["rmtl/per_view"] = per_view
    info["rmtl/reward"] = float(reward)
    info["rmtl/env_reward"] = float(env_reward)


class MicroTaskReward(gym.Wrapper):
    """Replaces a Gymnasium env's reward with the micro-task VLM reward.

    Args:
        env: Any env that renders RGB (``render_mode="rgb_array"``), or give ``cameras``.
        model: A :class:`~rmtl.reward.model.RewardModel`.
        micro_task: Who picks the micro-task: a callable on the observation (``obs -> int``),
            a fixed index, or :func:`rule` for an rmtl task's rule; None for a one-prompt model.
        cameras: ``env -> frame(s)``: one ``(H, W, 3)`` frame, a ``(V, H, W, 3)`` stack or a list
            of equal-sized views (default: ``env.render()``).
        shaping: ``banded`` (default), ``calibrated``, ``literal``, ``none``, a dict or a
            :class:`~rmtl.config.schema.ShapingConfig`; None: the raw score is the reward.
        success_key: ``info`` key that marks success (e.g. ``is_success``); None: no bonus.
        success_bonus: Added on a success step, after shaping.
        states: ``obs -> (S,)`` state vector the PRIVILEGED surrogate embeds (default: the
            observation flattened); unused by models that read pixels.
        keep_env_reward: Add the env's own reward too (default: replace it).
    """

    def __init__(
        self,
        env: gym.Env,
        model: RewardModel,
        micro_task=None,
        *,
        cameras=None,
        shaping="banded",
        success_key: str | None = None,
        success_bonus: float = 1.0,
        states=None,
        keep_env_reward: bool = False,
    ):
        super().__init__(env)
        self.model = model
        self.select = _selector(micro_task, model)
        self.frames = None if model.from_states else _Frames(env, cameras)
        self.core = _Core(model, 1, shaping, success_bonus, states)
        self.success_key = success_key
        self.keep_env_reward = bool(keep_env_reward)
        self.phase: int | None = None  # the micro-task the next step acts in

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.core.episode_end(0)
        self.phase = int(self.select(obs))
        info["rmtl/phase"] = self.phase
        return obs, info

    def step(self, action):
        if self.phase is None:
            raise RuntimeError("MicroTaskReward: call reset() before step()")
        phase = self.phase
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        frames = None if self.frames is None else self.frames()[None]  # before any reset
        states = self.core.states(obs)[None] if self.model.from_states else None
        success = np.array([bool(info.get(self.success_key, False)) if self.success_key else False])
        rewards, raw, per_view = self.core.reward(frames, np.array([phase]), states, success)
        reward = float(rewards[0]) + (float(env_reward) if self.keep_env_reward else 0.0)
        _fill_info(info, phase, raw[0], per_view[0], reward, env_reward)
        if terminated or truncated:
            self.core.episode_end(0)
        self.phase = int(self.select(obs))
        return obs, reward, terminated, truncated, info

    def state_dict(self) -> dict:
        """The reward's state (calibration, the episode's shaping, the next micro-task)."""
        return {**self.core.state_dict(), "phase": self.phase}

    def load_state_dict(self, state: dict) -> None:
        self.core.load_state_dict(state)
        self.phase = None if state["phase"] is None else int(state["phase"])


class RenderInStep(gym.Wrapper):
    """Puts the step's frames in ``info["rmtl/frames"]``, rendered inside ``step`` (so before
    the vec env's auto-reset): what :class:`VecMicroTaskReward` reads. Wrap each sub-env."""

    def __init__(self, env: gym.Env, cameras=None):
        super().__init__(env)
        self.frames = _Frames(env, cameras)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info[FRAMES_KEY] = self.frames()
        return obs, reward, terminated, truncated, info


def _slice(obs, i: int):
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


try:
    from stable_baselines3.common.vec_env import VecEnvWrapper as _VecEnvWrapper
except ImportError:  # pragma: no cover - SB3 is a dependency; the class needs it
    _VecEnvWrapper = object


class VecMicroTaskReward(_VecEnvWrapper):
    """The micro-task VLM reward on an SB3 vec env: all envs' frames scored in one batched pass.

    Each sub-env must be wrapped in :class:`RenderInStep` (the frames must be rendered before
    the vec env resets a finished env). Same arguments as :class:`MicroTaskReward`; ``micro_task``
    and ``states`` see one env's observation. For a finished env the micro-task of the next
    step is chosen on its reset observation, and the surrogate embeds its
    ``terminal_observation``.
    """

    def __init__(
        self,
        venv,
        model: RewardModel,
        micro_task=None,
        *,
        shaping="banded",
        success_key: str | None = None,
        success_bonus: float = 1.0,
        states=None,
        keep_env_reward: bool = False,
    ):
        super().__init__(venv)
        self.model = model
        self.select = _selector(micro_task, model)
        self.core = _Core(model, self.num_envs, shaping, success_bonus, states)
        self.success_key = success_key
        self.keep_env_reward = bool(keep_env_reward)
        self.phases: np.ndarray | None = None

    def _choose(self, obs) -> np.ndarray:
        return np.array([int(self.select(_slice(obs, i))) for i in range(self.num_envs)])

    def reset(self):
        obs = self.venv.reset()
        for i in range(self.num_envs):
            self.core.episode_end(i)
        self.phases = self._choose(obs)
        return obs

    def step_async(self, actions) -> None:
        self.venv.step_async(actions)

    def step_wait(self):
        if self.phases is None:
            raise RuntimeError("VecMicroTaskReward: call reset() before step()")
        phases = self.phases
        obs, env_rewards, dones, infos = self.venv.step_wait()
        frames = None
        if not self.model.from_states:
            if any(FRAMES_KEY not in info for info in infos):
                raise ValueError(
                    "VecMicroTaskReward: no frames in info; wrap each sub-env in "
                    "rmtl.reward.RenderInStep (frames must be rendered before the auto-reset)"
                )
            frames = np.stack([info.pop(FRAMES_KEY) for info in infos])
        states = None
        if self.model.from_states:
            states = np.stack(
                [
                    self.core.states(
                        infos[i]["terminal_observation"] if dones[i] else _slice(obs, i)
                    )
                    for i in range(self.num_envs)
                ]
            )
        success = np.array(
            [
                bool(info.get(self.success_key, False)) if self.success_key else False
                for info in infos
            ]
        )
        rewards, raw, per_view = self.core.reward(frames, phases, states, success)
        if self.keep_env_reward:
            rewards = (rewards + np.asarray(env_rewards, dtype=np.float32)).astype(np.float32)
        for i, info in enumerate(infos):
            _fill_info(info, phases[i], raw[i], per_view[i], rewards[i], env_rewards[i])
            if dones[i]:
                self.core.episode_end(i)
        self.phases = self._choose(obs)
        return obs, rewards, dones, infos

    def state_dict(self) -> dict:
        return {
            **self.core.state_dict(),
            "phases": None if self.phases is None else self.phases.tolist(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.core.load_state_dict(state)
        self.phases = None if state["phases"] is None else np.asarray(state["phases"], np.int64)
