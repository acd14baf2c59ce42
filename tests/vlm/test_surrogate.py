"""The privileged surrogate VLM: determinism per seed and CLIP-like score geometry."""

import numpy as np
import pytest
import torch

from rmtl.config.schema import Config, SurrogateConfig
from rmtl.vlm.reward_model import VLMRewardModel
from rmtl.vlm.surrogate import SurrogateVLM
from tests.fakes import LIFT

SC = Config().scorer  # the default task's prompts
VIEWS = ["wide_view", "front", "side"]


def make(seed=0, **kw):
    return SurrogateVLM(SurrogateConfig(**kw), SC, seed, LIFT)


def states(n, seed=0):
    return np.random.default_rng(seed).standard_normal((n, 25))


def test_text_geometry_is_the_configured_cosines():
    s = make(prompt_baseline_cos=0.8, prompt_prompt_cos=0.7)
    T = s.embed_text([SC.baseline_prompt, *SC.prompts]).double().numpy()
    G = T @ T.T
    np.testing.assert_allclose(np.diag(G), 1.0, atol=1e-6)
    np.testing.assert_allclose(G[0, 1:], 0.8, atol=1e-6)
    assert G[1, 2] == pytest.approx(0.7, abs=1e-6) and G[2, 3] == pytest.approx(0.7, abs=1e-6)
    # an unknown prompt (e.g. a negative prompt) is a seeded unit vector, cosine 0.5 to b
    o = s.embed_text(["a blue ball", "a blue ball"]).double().numpy()
    np.testing.assert_array_equal(o[0], o[1])
    assert o[0] @ T[0] == pytest.approx(0.5, abs=1e-6)


def test_image_embeddings_have_exactly_the_drawn_cosines_without_noise():
    s = make(noise=0.0, bias=0.0, signal=0.02, crosstalk=0.5, image_text_cos=0.25)
    p = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, 1.0]])
    x = s.embed_progress(p, states(2), VIEWS)
    assert x.shape == (2, 3, s.cfg.dim)
    np.testing.assert_allclose(np.linalg.norm(x, axis=-1), 1.0, atol=1e-12)
    T = s.embed_text([SC.baseline_prompt, *SC.prompts]).double().numpy()
    c = x[0, 0] @ T.T
    # baseline 0.25; approach 0.25 + 0.02 * 1; align/grasp 0.25 + 0.02 * 0.5 * mean(1, 0)
    np.testing.assert_allclose(c, [0.25, 0.27, 0.255, 0.255], atol=1e-6)
    c = x[1, 2] @ T.T
    np.testing.assert_allclose(
        c,
        [
            0.25,
            0.25 + 0.02 * (0.5 + 0.5 * 0.75),
            0.25 + 0.02 * (0.5 + 0.5 * 0.75),
            0.25 + 0.02 * (1 + 0.5 * 0.5),
        ],
        atol=1e-6,
    )


def test_deterministic_per_seed_and_state():
    a, b, c = make(seed=3), make(seed=3), make(seed=4)
    p = np.random.default_rng(1).uniform(size=(5, 3))
    st = states(5)
    xa = a.embed_progress(p, st, VIEWS)
    np.testing.assert_array_equal(xa, b.embed_progress(p, st, VIEWS))
    assert not np.allclose(xa, c.embed_progress(p, st, VIEWS))
    # same frame (state) -> same embedding, wherever it appears in a batch
    np.testing.assert_array_equal(xa[2], a.embed_progress(p[2:3], st[2:3], VIEWS)[0])
    # another state -> other noise
    st2 = st.copy()
    st2[0, 0] += 1e-9
    assert not np.array_equal(xa[0], a.embed_progress(p[:1], st2[:1], VIEWS)[0])


def test_score_geometry_through_the_real_scorer_is_clip_like():
    s = make()  # defaults
    rm = VLMRewardModel(s, SC.prompts, SC.baseline_prompt, 0.9, views=VIEWS)
    rng = np.random.default_rng(0)
    p = rng.uniform(size=(400, 3))
    x = torch.tensor(s.embed_progress(p, states(400), VIEWS), dtype=torch.float32)
    r = rm.score_embeddings(x, rng.integers(0, 3, 400))
    # unit embeddings at alpha 0.9 and prompt-baseline cosine 0.8: high and narrow
    assert r.min() > 0.90 and r.max() < 0.98  # per view
    m = r.mean(1)  # the multi-view mean the reward uses
    assert m.min() > 0.93 and m.max() < 0.97
    assert 0.002 < m.std() < 0.02  # image-to-image spread of a few thousandths to a hundredth
    # the active prompt's score rises with its micro-task's progress
    lo = rm.score_embeddings(
        torch.tensor(s.embed_progress(np.zeros((200, 3)), states(200), VIEWS)).float(),
        np.zeros(200, int),
    )
    hi = rm.score_embeddings(
        torch.tensor(
            s.embed_progress(np.tile([1.0, 0, 0], (200, 1)), states(200, 1), VIEWS)
        ).float(),
        np.zeros(200, int),
    )
    assert hi.mean() - lo.mean() == pytest.approx(0.01, abs=0.004)


def test_zero_signal_carries_no_progress():
    s = make(signal=0.0)
    rm = VLMRewardModel(s, SC.prompts, SC.baseline_prompt, 0.9, views=VIEWS)
    a = rm.score_embeddings(
        torch.tensor(s.embed_progress(np.zeros((300, 3)), states(300), VIEWS)).float(),
        np.zeros(300, int),
    )
    b = rm.score_embeddings(
        torch.tensor(s.embed_progress(np.ones((300, 3)), states(300, 2), VIEWS)).float(),
        np.zeros(300, int),
    )
    assert abs(a.mean() - b.mean()) < 0.001


def test_surrogate_config_must_be_labelled_privileged():
    from rmtl.config.load import load_config
    from rmtl.errors import ConfigError

    cfg = load_config("surrogate")
    assert cfg.privileged and cfg.vlm.is_surrogate
    with pytest.raises(ConfigError, match="privileged"):
        load_config("smoke", ["vlm.model=surrogate"])


def test_surrogate_needs_no_frames_but_can_render_for_timing():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rmtl.config.load import load_config
    from rmtl.phases.rule import RuleSelector
    from rmtl.rewards.vec_reward import VecRewardWrapper
    from rmtl.run.build import make_embedder, make_reward_model, make_term
    from tests.fakes import FakeLiftEnv

    for render in (False, True):
        cfg = load_config("surrogate", [f"vlm.surrogate.render={str(render).lower()}"])
        term = make_term(cfg, make_reward_model(cfg, make_embedder(cfg)))
        assert term.needs_frames is render and term.privileged
        nv = len(cfg.render.views)
        venv = DummyVecEnv([lambda nv=nv: FakeLiftEnv(horizon=4, n_views=nv)])
        w = VecRewardWrapper(venv, term, RuleSelector(LIFT), cfg.shaping)
        w.reset()
        _, rew, _, infos = w.step(np.zeros((1, 4)))
        # scored from the state either way: frames (when rendered) are consumed, not embedded
        assert infos[0]["rmtl/per_view"].shape == (len(cfg.render.views),)
        assert "rmtl/frames" not in infos[0] and np.isfinite(rew).all()
