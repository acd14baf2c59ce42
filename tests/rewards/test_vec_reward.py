import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from rmtl.config.schema import ShapingConfig
from rmtl.phases.rule import RuleSelector
from rmtl.rewards.shaping import adaptive_step, initial_state
from rmtl.rewards.terms import DenseTerm, SparseTerm, VLMTerm
from rmtl.rewards.vec_reward import VecRewardWrapper
from rmtl.vlm.reward_model import VLMRewardModel
from tests.fakes import LIFT, FakeEmbedder, FakeLiftEnv

PROMPTS = ["approach", "align", "grasp"]
LITERAL = ShapingConfig(mode="literal")


def make(n=2, term=None, **kw):
    venv = DummyVecEnv([lambda: FakeLiftEnv(**kw) for _ in range(n)])
    emb = FakeEmbedder()
    rm = VLMRewardModel(emb, PROMPTS, "baseline", 0.9, batch_size=3)
    term = term or VLMTerm(rm)
    return (
        VecRewardWrapper(venv, term, RuleSelector(LIFT), LITERAL, 1.0),
        emb,
        rm,
    )


def test_vlm_reward_is_shaped_mean_over_views_plus_bonus():
    w, emb, rm = make(n=2, horizon=6, success_at=4, n_views=2)
    obs = w.reset()
    # gripper starts 0.3 m away -> approach (phase 0) for both
    assert obs["phase"].tolist() == [[1, 0, 0], [1, 0, 0]]
    states = [initial_state(LITERAL) for _ in range(2)]
    for t in range(1, 5):
        calls, seen = emb.calls, emb.images_seen
        acted = w.phases
        obs, rew, dones, infos = w.step(np.zeros((2, 4)))
        # all envs x views in one pass (batch 3 -> 2 chunks for 4 images), one pass per step
        assert emb.images_seen - seen == 4 and emb.calls - calls == 2
        for i in range(2):
            frames = w.venv.envs[i].frames() if not dones[i] else None
            per_view = infos[i]["rmtl/per_view"]
            assert per_view.shape == (2,)
            if frames is not None:
                want = rm.score(frames[None], acted[i : i + 1])[0]
                np.testing.assert_allclose(per_view, want, rtol=1e-6)
            raw = per_view.mean()
            assert infos[i]["rmtl/raw_reward"] == pytest.approx(raw)
            shaped = adaptive_step(states[i], raw, LITERAL)["shaped"]
            bonus = 1.0 if t == 4 else 0.0
            assert rew[i] == pytest.approx(shaped + bonus, abs=1e-6)
            assert "rmtl/frames" not in infos[i]
    assert dones.all()  # success at step 4 terminates


def test_terminal_step_scores_terminal_frames_and_state():
    w, emb, rm = make(n=1, horizon=3, n_views=1)
    w.reset()
    for _ in range(3):
        obs, rew, dones, infos = w.step(np.array([[-1.0, 0, 0, 0]]))
    assert dones[0]
    env = w.venv.envs[0]
    # the frame scored at the terminal step shows step 3 of episode 0 (value 30), not the reset
    terminal_frame = np.full((1, 1, 8, 8, 3), 30, dtype=np.uint8)
    terminal_frame[:, 0, 0, 0] = 0
    want = rm.score(terminal_frame, np.array([infos[0]["rmtl/phase"]]))[0, 0]
    assert infos[0]["rmtl/per_view"][0] == pytest.approx(want, abs=1e-6)
    assert env.episode == 1 and obs["observation"][0, 24] == 0  # already reset
    assert infos[0]["terminal_observation"]["observation"][24] == 3
    assert infos[0]["terminal_observation"]["phase"].shape == (3,)


def test_dense_reward_uses_terminal_state_not_reset_state():
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=2, n_views=1)])
    w = VecRewardWrapper(venv, DenseTerm(LIFT), RuleSelector(LIFT))
    w.reset()
    w.step(np.array([[-1.0, 0, 0, 0]]))
    _, rew, dones, _ = w.step(np.array([[-1.0, 0, 0, 0]]))
    assert dones[0]
    assert rew[0] == pytest.approx(-0.2)  # 0.3 - 2 * 0.05, not -0.3 of the reset state


def test_shaping_state_resets_at_episode_start():
    w, *_ = make(n=1, horizon=2, n_views=1)
    w.reset()
    w.step(np.zeros((1, 4)))
    assert len(w.shaper.states[0].raw) == 1
    _, _, dones, _ = w.step(np.zeros((1, 4)))
    assert dones[0] and len(w.shaper.states[0].raw) == 0


def test_phase_follows_the_rule_and_is_written_to_obs():
    w, *_ = make(n=1, horizon=20, n_views=1, start_x=0.32)
    obs = w.reset()
    phases = []
    for _ in range(7):
        obs, _, _, infos = w.step(np.array([[-1.0, 0, 0, 0]]))  # 5 cm closer each step
        phases.append(int(np.argmax(obs["phase"][0])))
    # distances after each step: .27 .22 .17 .12 .07 .02 .03 -> bins (0,.04] (.04,.15] (.15,inf)
    assert phases == [0, 0, 0, 1, 1, 2, 2]
    assert w.phase_counts.sum() == 7


def test_nonfinite_scores_never_reach_ppo():
    class NaNTerm:
        needs_frames, shaped, privileged = False, True, False

        def __init__(self):
            self.t = 0

        def __call__(self, batch):
            self.t += 1
            vals = np.array([0.6, np.nan, np.inf][self.t % 3 :: 3] or [0.6])
            return np.resize(vals, len(batch.states)), {}

    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=50, n_views=1)])
    w = VecRewardWrapper(venv, NaNTerm(), RuleSelector(LIFT), ShapingConfig())
    w.reset()
    with pytest.warns(RuntimeWarning, match="non-finite"):
        for _ in range(6):
            _, rew, _, _ = w.step(np.zeros((1, 4)))
            assert np.isfinite(rew).all() and -1 <= rew[0] <= 0
    assert w.nonfinite_count == 4


def test_sparse_reward_is_bonus_only():
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=5, success_at=3, n_views=1)])
    w = VecRewardWrapper(venv, SparseTerm(LIFT), RuleSelector(LIFT), success_bonus=2.5)
    w.reset()
    rewards = [w.step(np.zeros((1, 4)))[1][0] for _ in range(3)]
    assert rewards == [0.0, 0.0, 2.5]


def test_phase_free_env_has_no_phase_key():
    venv = DummyVecEnv([lambda: FakeLiftEnv(phases=False, n_views=1)])
    w = VecRewardWrapper(venv, SparseTerm(LIFT), RuleSelector(LIFT))
    obs = w.reset()
    assert "phase" not in obs
    obs, *_ = w.step(np.zeros((1, 4)))
    assert "phase" not in obs


def test_reward_change_at_micro_task_switches_is_recorded():
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=20, n_views=1, start_x=0.32)])
    w = VecRewardWrapper(venv, DenseTerm(LIFT), RuleSelector(LIFT))
    w.reset()
    rewards = [w.step(np.array([[-1.0, 0, 0, 0]]))[1][0] for _ in range(7)]
    sw = w.pop_switches()
    # acted phases per step: 0 0 0 0 1 1 2 (chosen on the state before each step)
    assert [(a, b) for a, b, *_ in sw] == [(0, 1), (1, 2)]
    assert sw[0][3] == pytest.approx(rewards[4] - rewards[3])
    assert w.pop_switches() == []


def test_calibrated_shaping_in_the_wrapper_is_the_shaper_with_the_acted_phase():
    from rmtl.rewards.shaping import RewardShaper

    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=20, n_views=1, start_x=0.32)])
    rm = VLMRewardModel(FakeEmbedder(), PROMPTS, "baseline", 0.9)
    cfg = ShapingConfig(mode="calibrated")
    w = VecRewardWrapper(venv, VLMTerm(rm), RuleSelector(LIFT), cfg)
    ref = RewardShaper(cfg, 1, 3)
    w.reset()
    for _ in range(8):
        acted = int(w.phases[0])
        _, rew, _, infos = w.step(np.array([[-1.0, 0, 0, 0]]))
        want = ref.step(0, infos[0]["rmtl/raw_reward"], acted)["shaped"]
        assert infos[0]["rmtl/phase"] == acted and rew[0] == pytest.approx(want, abs=1e-6)
    assert w.state_dict()["shaping_calibration"] == ref.calibration.state_dict()


def test_nonfinite_bonus_never_reaches_ppo():
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=5, success_at=2, n_views=1)])
    w = VecRewardWrapper(venv, SparseTerm(LIFT), RuleSelector(LIFT), success_bonus=float("nan"))
    w.reset()
    with pytest.warns(RuntimeWarning, match="non-finite"):  # nan * 0 is nan: every step
        rewards = [w.step(np.zeros((1, 4)))[1][0] for _ in range(2)]
    assert rewards == [0.0, 0.0] and w.nonfinite_count == 2


def test_rule_reward_scores_the_acted_state_under_the_rules_micro_task():
    """Stage 2's choice-invariant return: the same term under the rule's micro-task."""
    from rmtl.phases.manager import ManagerSelector
    from rmtl.rewards.terms import OracleTerm, StepBatch, gather_facts
    from rmtl.tasks.fetch_lift import GRASP
    from rmtl.tasks.fetch_lift import distance_phase as rule_phase

    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=6, start_x=0.3) for _ in range(2)])
    m = ManagerSelector(LIFT, epsilon=0.0, hold=1, seed=0)
    m.training = False
    with torch.no_grad():  # a manager that always says grasp, far from the cube
        m.net.net[-1].weight.zero_()
        m.net.net[-1].bias.copy_(torch.tensor([0.0, 0.0, 50.0]))
    w = VecRewardWrapper(venv, OracleTerm(LIFT), m, rule_reward=True)
    w.reset()
    for _ in range(3):
        before = w.phaser._state.copy()
        _, rew, _, infos = w.step(np.zeros((2, 4)))
        for i, info in enumerate(infos):
            assert info["rmtl/phase"] == GRASP
            rule = int(rule_phase(np.linalg.norm(before[i, 6:9]))[()])
            assert info["rmtl/rule_phase"] == rule != GRASP
        states = np.stack([w.venv.venv.envs[i]._obs()["observation"] for i in range(2)])
        batch = StepBatch(states, np.array([rule, rule]), None, gather_facts(LIFT.facts, infos))
        want, _ = OracleTerm(LIFT)(batch)
        got = [i["rmtl/rule_reward"] for i in infos]
        np.testing.assert_allclose(got, want, rtol=1e-6)
        assert (np.asarray(got) < rew).all()  # grasp's band pays more: what the hazard exploits


class _AlwaysFirst(RuleSelector):
    """The rule's bookkeeping, but micro-task 0 always."""

    def select(self, states, episode_start):
        super().select(states, episode_start)
        return np.zeros(len(states), dtype=np.int64)

    def peek(self, states, env_idx):
        return np.zeros(len(env_idx), dtype=np.int64)


@pytest.mark.parametrize("mode", ["calibrated", "banded"])
def test_a_single_prompt_reward_is_shaped_as_one_task_whatever_the_rule_says(mode):
    """One prompt, one task: one calibration, one band, no switch offsets, no carry at the rule's
    switches -- the shaped sequence is the same whether the rule says 0..1..2 or 0 throughout,
    and it is a one-task shaper's (``banded`` does not squeeze it into the first of K bands)."""
    from rmtl.rewards.shaping import RewardShaper

    cfg = ShapingConfig(mode=mode)

    def run(selector):
        venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=20, n_views=1, start_x=0.32)])
        rm = VLMRewardModel(FakeEmbedder(), ["the one prompt"], "baseline", 0.9)
        w = VecRewardWrapper(venv, VLMTerm(rm, single_prompt=True, n_phases=3), selector, cfg)
        w.reset()
        out, raw, acted = [], [], []
        for _ in range(8):
            acted.append(int(w.phases[0]))
            _, rew, _, infos = w.step(np.array([[-1.0, 0, 0, 0]]))
            out.append(float(rew[0]))
            raw.append(infos[0]["rmtl/raw_reward"])
        return out, raw, acted, w

    by_rule, raw, acted, w = run(RuleSelector(LIFT))
    flat, raw_flat, acted_flat, _ = run(_AlwaysFirst(LIFT))
    assert len(set(acted)) == 3 and set(acted_flat) == {0}  # the rule did switch
    assert raw == raw_flat and by_rule == flat
    assert w.pop_switches() == []  # no micro-task switches in a one-task reward
    # the test can fail: the same raw scores shaped under the rule's phases come out differently
    ref = RewardShaper(cfg, 1, 3)
    under_rule = [ref.step(0, r, k)["shaped"] for r, k in zip(raw, acted)]
    assert not np.allclose(under_rule, by_rule, atol=1e-6)
    one_task = RewardShaper(cfg, 1, 1)
    np.testing.assert_allclose(by_rule, [one_task.step(0, r, 0)["shaped"] for r in raw], atol=1e-6)
