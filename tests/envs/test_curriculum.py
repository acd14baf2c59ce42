import numpy as np
import pytest
from stable_baselines3.common.vec_env import SubprocVecEnv

from rmtl.envs.curriculum import (
    Curriculum,
    CurriculumStage,
    should_advance,
    sync_envs,
)
from rmtl.envs.make import make_vec_env
from rmtl.tasks import get_task
from rmtl.tasks.fetch_common import PAPER_STAGES


def test_paper_stages():
    assert [s.difficulty for s in PAPER_STAGES] == [0, 0.15, 0.4, 0.65, 1.0]
    assert [(s.d_min, s.d_max) for s in PAPER_STAGES] == [
        (0, 0.08),
        (0.08, 0.25),
        (0.25, 0.5),
        (0.5, 0.75),
        (0.75, 1.0),
    ]
    assert [s.threshold for s in PAPER_STAGES] == [0.5, 0.5, 0.45, 0.4, None]
    assert [s.min_episodes for s in PAPER_STAGES] == [50, 80, 120, 150, 0]


def test_should_advance_hand_worked():
    st = CurriculumStage(0.0, 0.0, 0.1, threshold=0.5, min_episodes=4)
    assert not should_advance(st, [], window=3)
    assert not should_advance(st, [True, True, True], window=3)  # only 3 < 4 episodes played
    # 4 played; last 3 = F, T, T -> 2/3 >= 0.5
    assert should_advance(st, [False, False, True, True], window=3)
    # last 3 = T, F, F -> 1/3 < 0.5, even though overall 2/5 ... window rules
    assert not should_advance(st, [True, True, True, False, False], window=3)
    # exactly at threshold advances: last 4 = T, F, T, F -> 0.5
    assert should_advance(st, [True, False, True, False], window=4)
    ungated = CurriculumStage(1.0, 0.75, 1.0, threshold=None, min_episodes=0)
    assert not should_advance(ungated, [True] * 200, window=100)


def test_curriculum_progression_and_stage_counting():
    stages = [
        CurriculumStage(0.0, 0.0, 0.1, 0.5, 2),
        CurriculumStage(0.5, 0.4, 0.6, 1.0, 3),
        CurriculumStage(1.0, 0.9, 1.0, None, 0),
    ]
    c = Curriculum(stages, window=2)
    assert c.stage_index == 0 and c.d_range == (0.0, 0.1)
    assert not c.record(False, 0, env_steps=10)
    assert c.record(True, 0, env_steps=20)  # 2 episodes, last 2 = F, T -> 0.5: advance
    assert c.stage_index == 1 and c.history == [(0, 0), (1, 20)]
    # an episode that began at stage 0 and finished now does not count toward stage 1
    assert not c.record(True, 0)
    assert c.episodes_at_stage == 0 and c.episodes_total == 3
    assert not c.record(True, 1) and not c.record(True, 1)
    assert c.record(True, 1, env_steps=99)  # 3 played, last 2 both successes
    assert c.stage_index == 2
    for _ in range(10):
        assert not c.record(True, 2)  # last stage is ungated
    assert c.stage_index == 2


def test_disabled_curriculum_starts_at_the_last_stage():
    c = Curriculum(PAPER_STAGES, enabled=False)
    assert c.stage_index == 4 and c.d_range == (0.75, 1.0)


def test_state_dict_roundtrip_is_exact():
    c = Curriculum(PAPER_STAGES, window=100)
    rng = np.random.default_rng(0)
    for i in range(137):
        c.record(bool(rng.random() < 0.7), c.stage_index, env_steps=i * 40)
    state = c.state_dict()
    d = Curriculum(PAPER_STAGES, window=100)
    d.load_state_dict(state)
    assert d.state_dict() == state
    # and they keep evolving identically
    for i in range(50):
        ok = bool(rng.random() < 0.6)
        assert c.record(ok, c.stage_index, i) == d.record(ok, d.stage_index, i)
    assert c.state_dict() == d.state_dict()
    with pytest.raises(ValueError):
        Curriculum(PAPER_STAGES, window=50).load_state_dict(state)


def test_curriculum_stage_visible_in_subprocess_envs():
    venv = make_vec_env(2, seed=0, kind="subproc", task=get_task(), cameras=[])
    assert isinstance(venv, SubprocVecEnv)
    c = Curriculum(PAPER_STAGES)
    c.stage_index = 2
    sync_envs(venv, c)
    assert venv.get_attr("curriculum_stage") == [2, 2]
    assert venv.get_attr("difficulty_range") == [(0.25, 0.5), (0.25, 0.5)]
    venv.reset()
    infos = venv.reset_infos
    assert all(i["rmtl/curriculum_stage"] == 2 for i in infos)
    assert all(0.25 <= i["rmtl/difficulty"] <= 0.5 for i in infos)
    venv.close()
