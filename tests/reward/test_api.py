"""rmtl.reward: the micro-task reward outside rmtl's training loop."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from rmtl.config.schema import ShapingConfig
from rmtl.errors import WeightsError
from rmtl.phases.rule import RuleSelector
from rmtl.reward import MicroTaskReward, RenderInStep, RewardModel, VecMicroTaskReward, rule
from rmtl.rewards.terms import VLMTerm
from rmtl.rewards.vec_reward import VecRewardWrapper
from rmtl.vlm.reward_model import VLMRewardModel
from tests.fakes import LIFT, FakeEmbedder, FakeLiftEnv

PROMPTS = ["approach", "align", "grasp"]


def _fake_env(**kw):
    # 0.22 m from the cube: the rule moves from approach to align to grasp as it closes in
    return FakeLiftEnv(
        horizon=kw.pop("horizon", 8),
        success_at=kw.pop("success_at", 7),
        start_x=kw.pop("start_x", 0.22),
        **kw,
    )


def _frames(env):
    return env.unwrapped.frames()


def _actions(n_envs, steps, seed=0):
    a = np.random.default_rng(seed).uniform(-1, 1, (steps, n_envs, 4))
    a[..., 0] = -0.6 - 0.4 * np.abs(a[..., 0])  # toward the cube, 3-5 cm a step
    return a.astype(np.float32)


def _rmtl_train_reward(n, mode):
    venv = DummyVecEnv([lambda: _fake_env() for _ in range(n)])
    rm = VLMRewardModel(FakeEmbedder(), PROMPTS, "baseline", 0.9)
    return VecRewardWrapper(venv, VLMTerm(rm), RuleSelector(LIFT), ShapingConfig(mode=mode), 1.0)


def _run(venv, acts):
    venv.reset()
    out = [venv.step(a) for a in acts]
    rewards = np.array([r for _, r, _, _ in out])
    phases = [[i["rmtl/phase"] for i in infos] for *_, infos in out]
    dones = np.array([d for _, _, d, _ in out])
    return rewards, phases, dones


@pytest.mark.parametrize("mode", ["banded", "calibrated"])
def test_wrappers_reward_bit_for_bit_as_rmtl_train(mode):
    """Same frames, same micro-tasks (the rule): rmtl train's VecRewardWrapper, the vec wrapper
    and the Gymnasium wrapper give identical float32 rewards (the calibration is run-level:
    shared by a vec env's envs, so each wrapper is compared with a vec env of its size)."""
    n, steps = 2, 20
    acts = _actions(n, steps)
    want, phases, dones = _run(_rmtl_train_reward(n, mode), acts)
    assert len({p for row in phases for p in row}) == 3 and dones.sum() >= 4
    vec = VecMicroTaskReward(
        DummyVecEnv([lambda: RenderInStep(_fake_env(), _frames) for _ in range(n)]),
        RewardModel(FakeEmbedder(), PROMPTS, "baseline", 0.9),
        rule("fetch_lift"),
        shaping=mode,
        success_key="rmtl/success",
    )
    got, got_phases, got_dones = _run(vec, acts)
    assert want.dtype == np.float32 and got.dtype == np.float32
    assert got_phases == phases
    np.testing.assert_array_equal(got_dones, dones)
    np.testing.assert_array_equal(got, want)

    want1, phases1, _ = _run(_rmtl_train_reward(1, mode), acts[:, :1])
    single = DummyVecEnv(
        [
            lambda: MicroTaskReward(
                _fake_env(),
                RewardModel(FakeEmbedder(), PROMPTS, "baseline"),
                rule("fetch_lift"),
                cameras=_frames,
                shaping=mode,
                success_key="rmtl/success",
            )
        ]
    )
    got1, got_phases1, _ = _run(single, acts[:, :1])
    assert got_phases1 == phases1
    np.testing.assert_array_equal(got1, want1)


def test_the_gymnasium_wrapper_state_round_trips():
    acts = _actions(1, 13, seed=3)[:, 0]

    def make():
        return MicroTaskReward(
            _fake_env(horizon=6, success_at=None),
            RewardModel(FakeEmbedder(), PROMPTS, "baseline"),
            rule("fetch_lift"),
            cameras=_frames,
        )

    a = make()
    a.reset(seed=0)
    for act in acts[:8]:
        a.step(act)
    saved = pickle.loads(pickle.dumps(a.state_dict()))
    rest_a = [a.step(act)[1] for act in acts[8:]]

    def resumed(load):
        b = make()
        b.env.reset(seed=0)  # the user restores the env; the wrapper's state comes from `saved`
        for act in acts[:8]:
            b.env.step(act)
        if load:
            b.load_state_dict(copy.deepcopy(saved))
        else:
            b.reset(seed=0)
            b.env.reset(seed=0)
            for act in acts[:8]:
                b.env.step(act)
        return [b.step(act)[1] for act in acts[8:]]

    assert resumed(True) == rest_a
    assert resumed(False) != rest_a  # without the state: a fresh calibration, other rewards


def test_renders_before_the_auto_reset_and_scores_the_terminal_frame():
    model = RewardModel(FakeEmbedder(), PROMPTS, "baseline")
    vec = VecMicroTaskReward(
        DummyVecEnv([lambda: RenderInStep(_fake_env(horizon=3), _frames)]), model, 0, shaping=None
    )
    vec.reset()
    for _ in range(3):
        _, r, d, info = vec.step(np.zeros((1, 4)))
    assert d[0]
    env = vec.venv.envs[0].unwrapped
    env.t, env.episode = 3, 0  # the terminal state of episode 0 (the env has reset since)
    assert r[0] == np.float32(model.score(env.frames()[None], 0)[0])


class _ToyEmbedder:
    """Images embed on a quarter circle from the baseline (dark) to the target (bright)."""

    device = torch.device("cpu")

    def embed_text(self, prompts):
        rows = {"move right": [1.0, 0.0, 0.0], "a scene": [0.0, 1.0, 0.0]}
        return torch.tensor([rows[p] for p in prompts])

    def embed_images(self, frames):
        b = np.asarray(frames, dtype=np.float64).reshape(len(frames), -1).mean(1) / 255.0
        a = b * np.pi / 2
        return torch.tensor(np.stack([np.sin(a), np.cos(a), 0 * a], 1), dtype=torch.float32)


class _Line(gym.Env):
    """A point on [-1, 1] that the action moves; the frame's brightness shows where it is."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    render_mode = "rgb_array"

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = 0.0, 0
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.2 * float(np.clip(action[0], -1, 1)), -1, 1))
        self.t += 1
        return np.array([self.x], np.float32), 0.0, False, self.t >= 20, {}

    def render(self):
        return np.full((4, 4, 3), int(round((self.x + 1) / 2 * 255)), np.uint8)


def _mean_final_x(env, model):
    xs = []
    for s in range(5):
        obs, _ = env.reset(seed=s)
        for _ in range(20):
            obs, *_ = env.step(model.predict(obs, deterministic=True)[0])
        xs.append(float(obs[0]))
    return float(np.mean(xs))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sb3_learns_from_the_wrapped_reward(algo):
    """The toy both workers of rmtl must learn: PPO (the paper's) and SAC (the off-policy one)."""
    from stable_baselines3 import PPO, SAC

    torch.manual_seed(0)
    env = MicroTaskReward(
        _Line(), RewardModel(_ToyEmbedder(), ["move right"], "a scene"), shaping=None
    )
    if algo == "ppo":
        model = PPO(
            "MlpPolicy", env, n_steps=256, batch_size=64, learning_rate=3e-3, seed=0, device="cpu"
        )
        steps = 3072
    else:
        model = SAC(
            "MlpPolicy", env, learning_starts=100, batch_size=64, learning_rate=3e-3, seed=0,
            policy_kwargs={"net_arch": [32, 32]}, device="cpu",
        )  # fmt: skip
        steps = 1000
    before = _mean_final_x(env, model)
    model.learn(steps)
    after = _mean_final_x(env, model)
    assert after > 0.8 and after > before + 0.3, (before, after)


def test_predict_progress_shapes_and_calibration():
    model = RewardModel(_ToyEmbedder(), ["move right"], "a scene", alpha=0.0)
    levels = np.array([0, 64, 128, 255], np.uint8)
    frames = np.broadcast_to(levels[None, :, None, None, None], (2, 4, 4, 4, 3)).copy()
    raw = model.score(frames.reshape(8, 4, 4, 3), 0)
    # alpha = 0: the cosine to the target, sin(b * pi / 2)
    np.testing.assert_allclose(raw[:4], np.sin(levels / 255 * np.pi / 2), atol=1e-6)
    p = model.predict_progress(frames, 0)
    assert (
        p.shape == (2, 4) and p.dtype == np.float32 and model.calibration_source.startswith("each")
    )
    m, sd = raw.mean(), raw.std()
    np.testing.assert_allclose(p[0], np.clip((raw[:4] - m + 3 * sd) / (6 * sd), 0, 1), atol=1e-6)
    model.calibrate(frames.reshape(8, 4, 4, 3)[[0, 3]], 0)  # reference: the darkest and brightest
    p2 = model.predict_progress(frames[:1], 0)
    lo, hi = 0.5 - 1.5, 0.5 + 1.5  # mean 0.5, sd 0.5 of {0, 1}: bounds -1 and 2
    np.testing.assert_allclose(p2[0], (raw[:4] - lo) / (hi - lo), atol=1e-6)
    r = model.compute_reward(frames[:1], 0, success=np.array([[0, 0, 0, 1]]))
    np.testing.assert_allclose(r[0], p2[0] - 1 + np.array([0, 0, 0, 1]), atol=1e-6)
    with pytest.raises(ValueError, match="uint8"):
        model.predict_progress(frames.astype(np.float32), 0)


def test_surrogate_reward_model_embeds_states_and_is_privileged():
    def progress(states):
        return np.clip(np.stack([states[:, 0], states[:, 0] ** 2], 1), 0, 1)

    model = RewardModel.from_pretrained(
        "surrogate", progress=progress, prompts=["reach", "push"], seed=1
    )
    assert model.privileged and model.from_states and "PRIVILEGED" in model.label
    s = np.linspace(0, 1, 50)[:, None]
    assert np.corrcoef(model.score(None, 0, states=s), s[:, 0])[0, 1] > 0.5  # noisy, as set
    clean = RewardModel.from_pretrained(
        "surrogate", progress=progress, prompts=["reach", "push"], surrogate={"noise": 0.0}
    )
    assert np.all(np.diff(clean.score(None, 1, states=s)) > 0)  # rises with push progress
    control = RewardModel.from_pretrained(
        "surrogate", progress=progress, prompts=["reach", "push"], surrogate={"signal": 0.0}
    )
    assert abs(np.corrcoef(control.score(None, 0, states=s), s[:, 0])[0, 1]) < 0.4


def test_from_pretrained_loads_an_open_clip_architecture_and_refuses_non_models(
    tmp_path, monkeypatch
):
    import rmtl.vlm.embedder as embedder

    monkeypatch.setattr(embedder, "_hub_reachable", lambda *a, **k: False)  # offline, as here
    monkeypatch.setattr(embedder, "_cached_hub_file", lambda repo: None)
    m = RewardModel.from_pretrained(
        "PE-Core-T-16-384", pretrained=None, task="fetch_lift", image_size=32, device="cpu"
    )
    assert m.n_micro_tasks == 3 and "RANDOM" in m.label
    assert m.score(np.zeros((2, 2, 32, 32, 3), np.uint8), [0, 2]).shape == (2,)
    with pytest.raises(WeightsError, match="pass pretrained=/path/to/weights"):  # offline here
        RewardModel.from_pretrained("PE-Core-T-16-384", task="fetch_lift", device="cpu")
    with pytest.raises(WeightsError, match="not a model"):
        RewardModel.from_pretrained("no-such-model", prompts=["a"], baseline="b")
    with pytest.raises(WeightsError, match="not a distilled student"):
        RewardModel.from_pretrained(tmp_path, prompts=["a"], baseline="b")


def test_bad_inputs_are_one_clear_error():
    model = RewardModel(FakeEmbedder(), PROMPTS, "baseline")
    with pytest.raises(ValueError, match="rgb_array"):
        MicroTaskReward(_fake_env(), model, 0)  # no rgb rendering, no cameras
    with pytest.raises(ValueError, match="micro_task"):
        MicroTaskReward(_fake_env(), model, cameras=_frames)  # 3 prompts, no selector
    w = MicroTaskReward(
        _fake_env(),
        model,
        0,
        cameras=lambda e: [np.zeros((8, 8, 3), np.uint8), np.zeros((4, 4, 3), np.uint8)],
    )
    w.reset()
    with pytest.raises(ValueError, match="different sizes"):
        w.step(np.zeros(4))
    vec = VecMicroTaskReward(DummyVecEnv([lambda: _Line()]), model, 0)
    vec.reset()
    with pytest.raises(ValueError, match="RenderInStep"):
        vec.step(np.zeros((1, 1)))


def test_the_pusher_example_runs_as_written():
    import subprocess
    import sys
    from pathlib import Path

    example = Path(__file__).parents[2] / "docs" / "examples" / "pusher_sb3.py"
    assert len(example.read_text().splitlines()) < 40
    subprocess.run([sys.executable, str(example), "surrogate", "64", "0"], check=True, timeout=600)


def test_from_pretrained_reads_a_student_folder_with_its_own_prompts():
    from pathlib import Path

    from rmtl.vlm.student import StudentEmbedder

    folder = Path(__file__).parents[2] / "docs" / "distill" / "students" / "lift-s64-past"
    model = RewardModel.from_pretrained(folder, device="cpu")
    assert model.n_micro_tasks == 3 and model.label.startswith("student")
    assert model.privileged  # distilled from the PRIVILEGED surrogate: labelled so
    from rmtl.tasks import get_task

    task = get_task("fetch_lift")
    assert model.prompts == list(task.prompts) and model.baseline == task.baseline_prompt
    frames = np.random.default_rng(0).integers(0, 255, (3, 2, 64, 64, 3), dtype=np.uint8)
    ref = VLMRewardModel(StudentEmbedder(folder, device="cpu"), model.prompts, model.baseline, 0.9)
    np.testing.assert_array_equal(
        model.score_views(frames, [0, 1, 2]), ref.score(frames, np.array([0, 1, 2]))
    )


def test_the_vec_wrapper_gives_the_surrogate_the_terminal_state():
    """A finished env's step is scored on its terminal observation, not the reset one."""

    def progress(states):  # the fake env's step counter (state[24]) as progress
        return np.repeat(np.clip(states[:, 24:25] / 3.0, 0, 1), 3, axis=1)

    model = RewardModel.from_pretrained(
        "surrogate", progress=progress, prompts=PROMPTS, surrogate={"noise": 0.0, "bias": 0.0}
    )
    vec = VecMicroTaskReward(
        DummyVecEnv([lambda: _fake_env(horizon=3, success_at=None)]), model, 0, shaping=None
    )
    vec.reset()
    raws = [vec.step(np.zeros((1, 4)))[3][0]["rmtl/raw_reward"] for _ in range(3)]
    assert raws[0] < raws[1] < raws[2]  # the terminal step (t = 3) scores highest, not as t = 0
    full = model.score(None, 0, states=np.array([[0.0] * 24 + [3.0]]))[0]
    assert raws[2] == pytest.approx(full, abs=1e-6)
