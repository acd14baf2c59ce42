import numpy as np

from rmtl.envs.visual import wood_texture
from tests.fakes import FetchLiftEnv


def test_visual_domain_leaves_physics_identical():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(25, 4))
    trajs = []
    for visual in (True, False):
        env = FetchLiftEnv(cameras=[], visual_domain=visual)
        obs, _ = env.reset(seed=7, options={"difficulty": 0.5})
        states = [obs["observation"].copy()]
        for a in actions:
            obs, *_ = env.step(a)
            states.append(obs["observation"].copy())
        trajs.append((np.array(states), env.data.qpos.copy(), env.data.qvel.copy()))
        env.close()
    for a, b in zip(trajs[0], trajs[1]):
        np.testing.assert_array_equal(a, b)


def test_visual_domain_changes_appearance():
    frames = []
    for visual in (True, False):
        env = FetchLiftEnv(cameras=["front"], width=64, visual_domain=visual)
        env.reset(seed=0)
        frames.append(env.render_views()[0].astype(float))
        env.close()
    vis, stock = frames
    assert np.abs(vis - stock).mean() > 10
    # the cube is saturated red somewhere in the domain-adapted view
    r, g, b = vis[..., 0], vis[..., 1], vis[..., 2]
    assert ((r > 150) & (g < 60) & (b < 60)).sum() > 5


def test_wood_texture_is_brown_and_grainy():
    t = wood_texture(64, 64).astype(float)
    assert t.shape == (64, 64, 3)
    assert (t[..., 0] > t[..., 1]).all() and (t[..., 1] > t[..., 2]).mean() > 0.95
    assert t[..., 0].std() > 10
