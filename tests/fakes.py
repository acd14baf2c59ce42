"""Tiny stand-ins for the Fetch env and the VLM, for fast wrapper tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from rmtl.tasks import get_task

LIFT = get_task("fetch_lift")  # the task the fakes stand in for (constructors need a task)


class FakeLiftEnv(gym.Env):
    """Same observation/info layout as FetchLiftEnv, trivial dynamics.

    The gripper moves along x by ``0.05 * action[0]``; the cube sits at the origin. Success at step
    ``success_at`` (if given); truncation after ``horizon`` steps. Frames are ``(V, 8, 8, 3)``
    whose brightness encodes the step index (so tests can tell which state a frame shows).
    """

    metadata = {"render_modes": []}

    def __init__(self, horizon=5, success_at=None, n_views=2, phases=True, start_x=0.3):
        self.horizon, self.success_at, self.n_views = horizon, success_at, n_views
        self.start_x = start_x
        box = gym.spaces.Box(-np.inf, np.inf, (25,), dtype=np.float64)
        g = gym.spaces.Box(-np.inf, np.inf, (3,), dtype=np.float64)
        spaces = {"observation": box, "achieved_goal": g, "desired_goal": g}
        if phases:
            spaces["phase"] = gym.spaces.Box(0.0, 1.0, (3,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.rest_height = 0.0
        self.episode = -1

    def _obs(self):
        s = np.zeros(25)
        s[0] = self.x  # gripper x
        s[3:6] = 0.0  # cube at origin
        s[6] = -self.x  # object - gripper
        s[24] = self.t  # step counter, for identifying states
        obs = {"observation": s, "achieved_goal": np.zeros(3), "desired_goal": np.zeros(3)}
        if "phase" in self.observation_space.spaces:
            obs["phase"] = np.array([1.0, 0.0, 0.0])
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t, self.x = 0, self.start_x
        return self._obs(), {"rmtl/curriculum_stage": 0, "rmtl/difficulty": 1.0}

    def frames(self):
        v = np.full((self.n_views, 8, 8, 3), 10 * self.t + self.episode, dtype=np.uint8)
        v[:, 0, 0] = np.arange(self.n_views)[:, None]  # views differ
        return v

    def step(self, action):
        self.t += 1
        self.x = float(self.x + 0.05 * np.clip(action[0], -1, 1))
        success = self.success_at is not None and self.t == self.success_at
        info = {
            "rmtl/success": success,
            # the Fetch scene's step facts (fetch_common.FETCH_FACTS)
            "rmtl/rest_height": self.rest_height,
            "rmtl/grasped": success,
            "rmtl/object_start": np.zeros(3),
            "rmtl/frames": self.frames(),  # rendered inside step, before any reset
            "rmtl/curriculum_stage": 0,
        }
        return self._obs(), float(success), success, self.t >= self.horizon, info


class FakeEmbedder:
    """Embeds an image as a fixed unit vector chosen by its mean brightness; text by hashing."""

    device = torch.device("cpu")

    def __init__(self, dim=8):
        self.dim = dim
        self.calls = 0
        self.images_seen = 0

    def embed_text(self, prompts):
        out = []
        for p in prompts:
            rng = np.random.default_rng(abs(hash(p)) % (2**32))
            v = rng.standard_normal(self.dim)
            out.append(v / np.linalg.norm(v))
        return torch.tensor(np.array(out), dtype=torch.float32)

    def embed_images(self, frames):
        self.calls += 1
        frames = np.asarray(frames)
        self.images_seen += len(frames)
        m = frames.reshape(len(frames), -1).mean(axis=1)
        angle = m / 255.0 * np.pi
        v = np.zeros((len(frames), self.dim))
        v[:, 0], v[:, 1] = np.cos(angle), np.sin(angle)
        return torch.tensor(v, dtype=torch.float32)


def FetchLiftEnv(**kwargs):
    """The real MuJoCo env of the paper's task (``fetch_lift``), for env-level tests."""
    from rmtl.envs.fetch import FetchTaskEnv
    from rmtl.tasks import get_task

    return FetchTaskEnv(get_task("fetch_lift"), **kwargs)
