import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from rmtl.envs.cameras import check_not_blank
from rmtl.errors import RenderError
from rmtl.tasks.fetch_common import FETCH_CAMERAS as DEFAULT_CAMERAS
from rmtl.tasks.fetch_common import ScriptedPicker
from tests.fakes import FetchLiftEnv

VIEWS = ["wide_view", "front", "close_up"]


def test_frames_shape_and_not_blank():
    env = FetchLiftEnv(cameras=VIEWS, width=64, height=48)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4))
    f = info["rmtl/frames"]
    assert f.shape == (3, 48, 64, 3) and f.dtype == np.uint8
    check_not_blank(f)
    # different cameras see different pictures
    assert np.abs(f[0].astype(int) - f[1]).mean() > 5
    env.close()


def test_blank_frames_are_rejected():
    frames = np.zeros((2, 32, 32, 3), dtype=np.uint8)
    frames[0, ::8, ::8] = np.arange(16).reshape(4, 4, 1)  # view 0 has content on the subsample grid
    with pytest.raises(RenderError, match=r"view\(s\) \[1\]"):
        check_not_blank(frames)


def test_closing_one_renderer_does_not_blank_another():
    a = FetchLiftEnv(cameras=["front"], width=48)
    b = FetchLiftEnv(cameras=["front"], width=48)
    a.reset(seed=0)
    b.reset(seed=0)
    before = b.render_views().copy()
    a.close()  # frees a's GL context, which may have been current
    after = b.render_views()
    check_not_blank(after)
    np.testing.assert_array_equal(before, after)
    renderer = b._renderer
    b.close()
    with pytest.raises(RenderError, match="after close"):
        renderer.render()


def test_fast_path_matches_plain_gymnasium_render():
    names = list(DEFAULT_CAMERAS)
    fast = FetchLiftEnv(cameras=names, width=96)
    plain = FetchLiftEnv(cameras=names, width=96, render_mode="rgb_array", fast_render=False)
    fast.reset(seed=3)
    plain.reset(seed=3)
    for _ in range(3):
        a = np.array([0.3, -0.2, 0.1, 1.0])
        fast.step(a)
        plain.step(a)
    f, p = fast.render_views().astype(int), plain.render_views_plain().astype(int)
    assert f.shape == p.shape
    # With multisampling off on both, the one-buffer grid path reproduces the plain path.
    plain_noaa = FetchLiftEnv(cameras=names, width=96, render_mode="rgb_array", fast_render=False)
    plain_noaa.model.vis.quality.offsamples = 0
    plain_noaa.reset(seed=3)
    for _ in range(3):
        plain_noaa.step(np.array([0.3, -0.2, 0.1, 1.0]))
    exact = np.abs(f - plain_noaa.render_views_plain().astype(int))
    assert exact.mean() < 0.1 and (exact > 2).mean() < 2e-3

    # Against the default (4x multisampled) plain path only high frequencies differ (edges and
    # the wood grain): 4x4 block means agree closely.
    def blocks(x):
        V, H, W, C = x.shape
        return x.reshape(V, H // 4, 4, W // 4, 4, C).mean(axis=(2, 4))

    assert np.abs(blocks(f) - blocks(p)).mean() < 6.0
    assert np.abs(f - p).mean() < 8.0
    for e in (fast, plain, plain_noaa):
        e.close()


def test_terminal_frames_belong_to_the_terminal_step():
    """Under a vec env with auto-reset, the frames of the success step show the terminal state."""
    seed = 5

    def make():
        return FetchLiftEnv(cameras=["front"], width=48, difficulty_range=(0.0, 0.0))

    venv = DummyVecEnv([make])
    venv.seed(seed)
    obs = venv.reset()
    picker = ScriptedPicker()
    actions = []
    for _ in range(40):
        a = picker({"observation": obs["observation"][0]})
        actions.append(a)
        obs, _, dones, infos = venv.step(a[None])
        if dones[0]:
            break
    assert dones[0] and infos[0]["rmtl/success"]
    vec_terminal = infos[0]["rmtl/frames"]
    # replay the same episode in a plain env and render the terminal state directly
    ref = make()
    ref.reset(seed=seed)
    for a in actions:
        ref.step(a)
    np.testing.assert_array_equal(vec_terminal, ref.render_views())
    # and it is not the next episode's first state
    assert np.abs(vec_terminal.astype(int) - venv.envs[0].render_views()).mean() > 1.0
    venv.close()
    ref.close()


def test_frames_keep_updating_after_other_envs_close():
    """Regression: closing gymnasium's viewer left its MjrContext to the GC, which freed *our*
    framebuffer; later frames silently stopped changing (stale, not blank)."""
    for res in (64, 48):
        fast = FetchLiftEnv(cameras=["front", "side"], width=res)
        plain = FetchLiftEnv(
            cameras=["front"], width=res, render_mode="rgb_array", fast_render=False
        )
        fast.reset(seed=0)
        plain.reset(seed=0)
        plain.render_views_plain()
        frames = []
        for _ in range(4):
            _, _, _, _, info = fast.step(np.array([1.0, 0.0, 0.0, 1.0]))
            frames.append(info["rmtl/frames"].copy())
        assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 0.5
        fast.close()
        plain.close()
        del fast, plain
