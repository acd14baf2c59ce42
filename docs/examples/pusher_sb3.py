"""SB3 PPO on Pusher-v5 with the micro-task reward. python pusher_sb3.py MODEL STEPS SEED; MODEL:
a student folder, an open_clip name, or surrogate / control (PRIVILEGED: reads state)."""

import sys

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

from rmtl.reward import MicroTaskReward, RewardModel

PROMPTS = ["a robot arm's fingertip touching a white puck", "a white puck on a red target"]
BASELINE = "a robot arm and a white puck on a table"


def micro_task(obs):  # obs[14:17] fingertip, [17:20] puck, [20:23] goal
    return int(np.linalg.norm(obs[14:17] - obs[17:20]) < 0.1)  # 0 reach, 1 push


def progress(s):  # PRIVILEGED: what the surrogate stands in with (distances from state)
    reach = 1 - np.clip(np.linalg.norm(s[:, 14:17] - s[:, 17:20], axis=1) / 0.8, 0, 1)
    push = 1 - np.clip(np.linalg.norm(s[:, 17:20] - s[:, 20:23], axis=1) / 0.5, 0, 1)
    return np.stack([reach, push], axis=1)


def make_env(model_name, seed=0):
    stand_in = model_name in ("surrogate", "control")  # control: the zero-signal twin
    knobs = {"signal": 0.0 if model_name == "control" else 0.06, "seed": seed}  # 0.06: easy
    kw = dict(prompts=PROMPTS, baseline=BASELINE, progress=progress, surrogate=knobs)
    model = RewardModel.from_pretrained("surrogate" if stand_in else model_name, **kw)
    size = 224 if model.from_states else model.input_size
    env = gym.make("Pusher-v5", render_mode="rgb_array", width=size, height=size)
    return MicroTaskReward(env, model, micro_task, shaping="banded")


if __name__ == "__main__":
    name, steps, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    PPO("MlpPolicy", make_env(name, seed), seed=seed, device="cpu").learn(steps)
