"""Step facts are the task's to declare (``Scene.facts``): the env class reports exactly those,
the engine puts them in ``info``, and the reward's step record carries them and nothing else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rmtl.envs.make import make_env
from rmtl.errors import RmtlError
from rmtl.rewards.terms import OracleTerm, StepBatch, StepFactsMissing, gather_facts
from rmtl.tasks import fetch_common as fc
from rmtl.tasks import get_task


def _scene(spec, **changes):
    return dataclasses.replace(spec, scene=dataclasses.replace(spec.scene, **changes))


def test_the_fetch_scene_declares_its_facts_and_its_env_reports_them():
    lift = get_task("fetch_lift")
    assert lift.facts == fc.FETCH_FACTS == ("rest_height", "grasped", "object_start")
    env = make_env(lift, seed=0)
    try:
        obs, _ = env.reset(seed=0)
        start = lift.state_of(obs)[lift.obs_slices["object_pos"]]
        _, _, _, _, info = env.step(np.zeros(4, np.float32))
        assert info["rmtl/rest_height"] == env.rest_height
        assert info["rmtl/grasped"] is False  # the gripper starts above the cube, open
        np.testing.assert_allclose(info["rmtl/object_start"], start)
        facts = gather_facts(lift.facts, [info, info])
        assert facts["grasped"].shape == (2,) and facts["object_start"].shape == (2, 3)
    finally:
        env.close()


def test_the_kitchen_declares_none_and_its_info_carries_no_fetch_field():
    kitchen = get_task("franka_kitchen")
    assert kitchen.facts == ()
    env = make_env(kitchen, seed=0)
    try:
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(9, np.float32))
        assert not {"rmtl/grasped", "rmtl/rest_height", "rmtl/object_start"} & set(info)
    finally:
        env.close()


def _recording_starts(spec, seen):
    def sample(rng, d, scene):
        seen.append(dict(scene))
        return spec.starts.sample(rng, d, scene)

    return dataclasses.replace(spec, starts=dataclasses.replace(spec.starts, sample=sample))


def test_a_start_sampler_gets_its_scenes_facts_and_no_other_scenes():
    lift, kitchen = get_task("fetch_lift"), get_task("franka_kitchen")
    seen_lift, seen_kitchen = [], []
    for spec, seen in ((lift, seen_lift), (kitchen, seen_kitchen)):
        env = make_env(_recording_starts(spec, seen), seed=0)
        try:
            env.reset(seed=0)
            if spec is lift:
                assert seen and all(f == {"rest_height": env.rest_height} for f in seen)
                assert env.rest_height == pytest.approx(fc.REST_HEIGHT)
            else:
                assert seen and all(f == {} for f in seen)
                assert not hasattr(env, "rest_height")  # a Fetch fact, not the engine's
        finally:
            env.close()


def test_an_env_class_that_reports_other_facts_is_one_line_at_the_first_step():
    lift = get_task("fetch_lift")
    spec = _scene(lift, facts=("rest_height", "grasped"))  # object_start not declared
    env = make_env(spec, seed=0)
    try:
        env.reset(seed=0)
        with pytest.raises(RmtlError, match=r"reports the step facts .*object_start.* declares"):
            env.step(np.zeros(4, np.float32))
    finally:
        env.close()


def test_a_progress_that_reads_an_undeclared_fact_is_one_line():
    lift = get_task("fetch_lift")
    s = np.zeros((2, lift.state_dim))
    batch = StepBatch(s, np.zeros(2, np.int64), None, {"grasped": np.zeros(2, bool)})
    with pytest.raises(StepFactsMissing, match="no fact 'rest_height'.*scene.facts") as e:
        OracleTerm(lift)(batch)
    assert "\n" not in str(e.value) and not str(e.value).startswith('"')
    with pytest.raises(StepFactsMissing, match="no 'rmtl/grasped'"):
        gather_facts(("grasped",), [{"rmtl/success": False}])


def test_the_oracle_reads_the_facts_it_is_given():
    """The lift's grasp progress moves with ``grasped`` (0.3 of it) and nothing else changes."""
    lift = get_task("fetch_lift")
    s = np.zeros((2, lift.state_dim))
    s[:, lift.obs_slices["object_pos"]] = [1.3, 0.75, fc.REST_HEIGHT]
    s[:, lift.obs_slices["grip_pos"]] = [1.3, 0.75, fc.REST_HEIGHT]
    facts = {"rest_height": np.full(2, fc.REST_HEIGHT), "grasped": np.array([False, True])}
    prog = lift.progress(StepBatch(s, np.full(2, 2), None, facts))
    assert prog[1, 2] - prog[0, 2] == pytest.approx(0.3)
    np.testing.assert_array_equal(prog[0, :2], prog[1, :2])


@pytest.mark.parametrize("bad", [("grasped", "grasped"), ("phase",), ("not a name",)])
def test_facts_must_be_distinct_names_none_of_the_engines(bad):
    with pytest.raises(ValueError, match="scene.facts must be distinct names"):
        _scene(get_task("fetch_lift"), facts=bad)
