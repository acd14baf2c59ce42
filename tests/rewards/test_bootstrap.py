"""SB3 adds gamma * V(terminal) to truncated steps: it must act on our *final* reward."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from rmtl.config.schema import ShapingConfig
from rmtl.phases.rule import RuleSelector
from rmtl.rewards.terms import VLMTerm
from rmtl.rewards.vec_reward import VecRewardWrapper
from rmtl.vlm.reward_model import VLMRewardModel
from tests.fakes import LIFT, FakeEmbedder, FakeLiftEnv


class Recorder(VecEnvWrapper):
    def __init__(self, venv):
        super().__init__(venv)
        self.rewards, self.infos, self.dones = [], [], []

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        self.rewards.append(rew.copy())
        self.dones.append(dones.copy())
        self.infos.append([dict(i) for i in infos])
        return obs, rew, dones, infos


def test_truncation_bootstrap_uses_final_vlm_reward():
    gamma = 0.9
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=3, n_views=2)])
    rm = VLMRewardModel(FakeEmbedder(), ["a", "b", "c"], "base", 0.9)
    reward = VecRewardWrapper(venv, VLMTerm(rm), RuleSelector(LIFT), ShapingConfig())
    rec = Recorder(reward)
    model = PPO(
        "MultiInputPolicy", rec, n_steps=7, batch_size=7, gamma=gamma, gae_lambda=1.0, seed=0
    )
    model._setup_learn(7, callback=None)
    cb = CallbackList([])
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, n_rollout_steps=7)
    buf = model.rollout_buffer
    ours = np.array(rec.rewards)[:, 0]
    truncated_steps = [t for t in range(7) if rec.dones[t][0]]
    assert truncated_steps == [2, 5]
    for t in range(7):
        if t in truncated_steps:
            term_obs = rec.infos[t][0]["terminal_observation"]
            obs_t = obs_as_tensor({k: v[None] for k, v in term_obs.items()}, model.device)
            with torch.no_grad():
                v_term = model.policy.predict_values(obs_t).item()
            assert buf.rewards[t, 0] == pytest.approx(ours[t] + gamma * v_term, abs=1e-5)
            # the step before an episode start: its return is exactly the bootstrapped reward
            assert buf.returns[t, 0] == pytest.approx(ours[t] + gamma * v_term, abs=1e-5)
        else:
            assert buf.rewards[t, 0] == pytest.approx(ours[t], abs=1e-6)
    # hand-computed lambda=1 return inside the first episode: r0 + g r1 + g^2 (r2 + g V(s3))
    r2b = buf.rewards[2, 0]
    assert buf.returns[0, 0] == pytest.approx(ours[0] + gamma * ours[1] + gamma**2 * r2b, abs=1e-5)
    # the scored reward is the shaped VLM score, in [-1, 0] (no success in this env)
    assert np.all((ours >= -1) & (ours <= 0))
