"""The env workers rmtl starts run SB3's protocol without importing torch."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import SubprocVecEnv

from rmtl.envs.make import _env_fn, make_vec_env
from rmtl.tasks import get_task

KW = dict(cameras=["front"], resolution=32, max_episode_steps=3)


def _maps(pid: int) -> str:
    return Path(f"/proc/{pid}/maps").read_text()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/PID/maps")
def test_the_workers_load_no_torch_and_step_as_sb3s_own():
    task = get_task("fetch_lift")
    lean = make_vec_env(2, 7, kind="subproc", task=task, **KW)
    fns = [functools.partial(_env_fn, dict(task=task, **KW), True) for _ in range(2)]
    sb3 = SubprocVecEnv(fns, start_method="forkserver")
    sb3.seed(7)
    try:
        assert isinstance(lean, SubprocVecEnv) and type(lean) is not SubprocVecEnv
        for p in lean.processes:  # the envs are built and render once they answer
            assert "torch" not in _maps(p.pid), "a worker imported torch"
            assert "libtriton" not in _maps(p.pid), "a worker loaded triton (only torch needs it)"
        assert any("torch" in _maps(p.pid) for p in sb3.processes)  # the check can fail
        assert any("libtriton" in _maps(p.pid) for p in sb3.processes)
        np.testing.assert_array_equal(lean.reset()["observation"], sb3.reset()["observation"])
        rng = np.random.default_rng(0)
        for t in range(5):  # 3-step episodes: t = 2 ends one, the workers reset by themselves
            act = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
            (oa, ra, da, ia), (ob, rb, db, ib) = lean.step(act), sb3.step(act)
            np.testing.assert_array_equal(oa["observation"], ob["observation"])
            np.testing.assert_array_equal(ra, rb)
            assert (da == db).all() and da.all() == (t == 2)
            for x, y in zip(ia, ib):
                assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
                assert ("terminal_observation" in x) == ("terminal_observation" in y) == (t == 2)
        assert lean.get_attr("max_episode_steps") == sb3.get_attr("max_episode_steps")
        lean.set_attr("rmtl_probe", 5)
        assert lean.get_attr("rmtl_probe", indices=[1]) == [5]
        assert lean.has_attr("rmtl_probe") and not lean.has_attr("no_such_attribute")
        assert lean.env_is_wrapped(Monitor) == [False, False] == sb3.env_is_wrapped(Monitor)
        assert lean.env_is_wrapped(gym.Env) == sb3.env_is_wrapped(gym.Env)
        assert lean.env_method("get_wrapper_attr", "max_episode_steps") == [3, 3]
        for p in lean.processes:  # asked about SB3's Monitor by name: still no torch
            assert "torch" not in _maps(p.pid)
    finally:
        lean.close(), sb3.close()
    assert all(not p.is_alive() for p in lean.processes)


def test_is_wrapped_compares_the_wrappers_by_name_as_sb3_does():
    from stable_baselines3.common.env_util import is_wrapped

    from rmtl.envs.worker import _is_wrapped, class_path

    env = gym.wrappers.TimeLimit(gym.make("CartPole-v1").unwrapped, 5)
    for cls in (gym.wrappers.TimeLimit, gym.Wrapper, Monitor, gym.Env, type(env.unwrapped)):
        assert _is_wrapped(env, class_path(cls)) == is_wrapped(env, cls), cls
    assert _is_wrapped(env, class_path(gym.wrappers.TimeLimit))  # the positive case is there
