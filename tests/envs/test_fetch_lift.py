import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rmtl.envs import fetch as fenv
from rmtl.tasks import fetch_common as fl
from rmtl.tasks import fetch_lift as lift
from rmtl.tasks.fetch_common import ScriptedPicker
from tests.fakes import FetchLiftEnv


@pytest.fixture(scope="module")
def env():
    e = FetchLiftEnv(cameras=[], width=64)
    yield e
    e.close()


def test_check_env():
    e = FetchLiftEnv(cameras=["front"], width=48)
    check_env(e, skip_render_check=True)
    e.close()


def test_observation_layout(env):
    obs, info = env.reset(seed=0)
    assert obs["observation"].shape == (25,)
    assert obs["phase"].tolist() == [1.0, 0.0, 0.0]
    env.set_phase(2)
    obs, *_ = env.step(np.zeros(4))
    assert obs["phase"].tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ValueError):
        env.set_phase(3)
    env.set_phase(0)


@pytest.mark.parametrize("task", ["fetch_lift", "fetch_push"])
def test_observation_is_the_stock_observation_bit_for_bit(task):
    """The cached observation (no per-call name lookups) equals gymnasium-robotics' own method on
    every array, over scripted and random steps, and the step returns it."""
    from rmtl.envs.make import make_env
    from rmtl.tasks import get_task

    spec = get_task(task)
    e = make_env(spec)
    base = e._base
    stock = super(type(base), base).generate_mujoco_observations
    rng = np.random.default_rng(0)
    try:
        for seed in range(2):
            obs, _ = e.reset(seed=seed)
            expert = spec.make_expert("expert")
            for t in range(30):
                a = expert(obs) if t < 20 else rng.uniform(-1, 1, 4)
                obs, *_ = e.step(a)
                for fast, ref in zip(base.generate_mujoco_observations(), stock()):
                    assert np.array_equal(fast, ref) and fast.dtype == ref.dtype
                np.testing.assert_array_equal(obs["observation"], base._get_obs()["observation"])
    finally:
        e.close()


def test_phase_free_mode():
    e = FetchLiftEnv(cameras=[], phases=False)
    obs, _ = e.reset(seed=0)
    assert "phase" not in obs and "phase" not in e.observation_space.spaces
    e.close()


def test_determinism_under_seed(env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(15, 4))

    def rollout():
        obs, _ = env.reset(seed=123)
        out = [obs["observation"].copy()]
        for a in actions:
            obs, *_ = env.step(a)
            out.append(obs["observation"].copy())
        return np.array(out)

    a, b = rollout(), rollout()
    np.testing.assert_array_equal(a, b)
    obs_other, _ = env.reset(seed=124)
    assert not np.allclose(obs_other["observation"], a[0])


@pytest.mark.parametrize("seed", range(8))
def test_easy_start_is_5cm_above_cube_with_open_fingers(env, seed):
    obs, info = env.reset(seed=seed, options={"difficulty": 0.0})
    s = obs["observation"]
    grip, obj = s[0:3], s[3:6]
    np.testing.assert_allclose(grip[:2], obj[:2], atol=2e-3)
    assert grip[2] - obj[2] == pytest.approx(fl.ABOVE_CUBE, abs=2e-3)
    assert s[9:11].min() > 0.045  # fingers open
    assert obj[2] == pytest.approx(env.rest_height, abs=1e-6)  # on the table, not pushed
    assert info["rmtl/difficulty"] == 0.0


def cube_contacts(env):
    """Names of the bodies touching the cube."""
    mj, m, d = env._mj, env.model, env.data
    names = set()
    for i in range(d.ncon):
        c = d.contact[i]
        if env._object_geom in (c.geom1, c.geom2):
            other = c.geom2 if c.geom1 == env._object_geom else c.geom1
            names.add(mj.mj_id2name(m, mj.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[other])))
    return names


def test_fingertips_not_inside_cube_at_easy_start(env):
    for seed in range(10):
        env.reset(seed=seed, options={"difficulty": 0.0})
        assert cube_contacts(env) <= {"table0"}


def test_placing_the_gripper_never_pushes_the_cube(env):
    """For every difficulty, the cube ends the reset exactly where it was sampled, at rest."""
    for seed in range(30):
        d = seed / 29
        obs, _ = env.reset(seed=seed, options={"difficulty": d})
        s = obs["observation"]
        obj = s[3:6]
        lo, hi = fl.object_region()
        assert np.all(obj[:2] >= lo - 1e-9) and np.all(obj[:2] <= hi + 1e-9)
        assert obj[2] == pytest.approx(env.rest_height, abs=1e-6)
        assert np.abs(s[14:20]).max() < 1e-9  # object linear/angular velocity zero
        # one no-op step later the cube is still where it was
        obs2, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
        np.testing.assert_allclose(obs2["observation"][3:6], obj, atol=2e-3)


def test_random_starts_in_reachable_workspace(env):
    lo, hi = fl.gripper_region()
    assert hi[0] <= fl.REACH_X_MAX
    errs = []
    for seed in range(30):
        obs, _ = env.reset(seed=seed, options={"difficulty": 1.0})
        grip = obs["observation"][0:3]
        errs.append(np.linalg.norm(grip - env._start_gripper_target))
        assert np.all(grip >= lo - 0.02) and np.all(grip <= hi + 0.02)
    # the arm actually gets where the start state says (the x clip is what keeps this small)
    assert max(errs) < 0.02, errs


def test_interpolated_start_stays_out_of_the_cube():
    obj = np.array([1.3, 0.75, 0.425])
    p = fl.interpolate_start(obj + [0, 0, 0.05], obj + [0.01, 0.0, -0.2], 0.5, obj)
    assert p[2] >= obj[2] + fl.ABOVE_CUBE
    far = fl.interpolate_start(obj + [0, 0, 0.05], obj + [0.4, 0.0, 0.1], 1.0, obj)
    np.testing.assert_allclose(far, obj + [0.4, 0.0, 0.1])


def test_success_needs_two_consecutive_steps_and_pays_bonus(env):
    obs, _ = env.reset(seed=5, options={"difficulty": 0.0})
    picker = ScriptedPicker()
    both, rewards, successes = [], [], []
    for _ in range(40):
        obs, r, terminated, truncated, info = env.step(picker(obs))
        both.append(info["rmtl/reached"] and info["rmtl/lifted"])
        rewards.append(r)
        successes.append(info["rmtl/success"])
        if terminated or truncated:
            break
    assert terminated and successes[-1]
    # success exactly at the second consecutive reached+lifted step
    first = next(i for i in range(1, len(both)) if both[i] and both[i - 1])
    assert len(both) - 1 == first
    assert rewards[-1] == fenv.SUCCESS_BONUS and all(r == 0.0 for r in rewards[:-1])
    assert info["rmtl/grasped"]


def test_success_parts():
    grip = np.array([1.3, 0.75, 0.47])
    assert lift.success_parts(grip, grip + [0, 0, 0.02], 0.425)[2:] == (True, True)
    assert lift.success_parts(grip, grip + [0, 0, 0.026], 0.425)[2] is False
    assert lift.success_parts(grip, np.array([1.3, 0.75, 0.444]), 0.425)[3] is False


def test_truncation_at_40(env):
    env.reset(seed=1, options={"difficulty": 1.0})
    for t in range(1, 41):
        _, _, terminated, truncated, _ = env.step(np.zeros(4))
        assert not terminated
        assert truncated == (t == 40)


def test_difficulty_drawn_from_range(env):
    env.set_difficulty_range(0.25, 0.5, stage=2)
    ds = [env.reset(seed=s)[1] for s in range(30)]
    assert all(0.25 <= i["rmtl/difficulty"] <= 0.5 for i in ds)
    assert all(i["rmtl/curriculum_stage"] == 2 for i in ds)
    with pytest.raises(ValueError):
        env.set_difficulty_range(0.6, 0.5)
    env.set_difficulty_range(1.0, 1.0, stage=0)


def test_get_set_state_continues_bit_identically():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(30, 4))
    a = FetchLiftEnv(cameras=[])
    a.set_difficulty_range(0.2, 0.6, stage=2)
    a.reset(seed=11)
    for act in actions[:12]:
        a.step(act)
    state = a.get_state()
    ref = [a.step(act)[0]["observation"].copy() for act in actions[12:]]
    # a fresh env, never reset, restored from the state, then resets through its own RNG
    b = FetchLiftEnv(cameras=[])
    obs = b.set_state(state)
    np.testing.assert_array_equal(obs["observation"], state["obs"]["observation"])
    assert b.curriculum_stage == 2 and b.difficulty_range == (0.2, 0.6)
    got = [b.step(act)[0]["observation"].copy() for act in actions[12:]]
    np.testing.assert_array_equal(np.array(ref), np.array(got))
    np.testing.assert_array_equal(a.reset()[0]["observation"], b.reset()[0]["observation"])
