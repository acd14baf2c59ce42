import numpy as np

from rmtl.envs.curriculum import Curriculum, CurriculumStage
from rmtl.train.callbacks import CurriculumCallback, PeriodicCallback, RunState


class FakeVenv:
    def __init__(self):
        self.calls = []

    def env_method(self, name, *args):
        self.calls.append((name, args))


class FakeModel:
    def __init__(self, venv):
        self.env = venv
        self.num_timesteps = 0

    def get_env(self):
        return self.env


def test_curriculum_callback_advances_and_syncs_envs():
    stages = [CurriculumStage(0, 0, 0.1, 0.5, 2), CurriculumStage(1, 0.9, 1.0, None, 0)]
    cur = Curriculum(stages, window=2)
    rs = RunState()
    advanced = []
    cb = CurriculumCallback(cur, rs, on_advance=lambda c, s: advanced.append((c.stage_index, s)))
    venv = FakeVenv()
    model = FakeModel(venv)
    cb.init_callback(model)

    def step(dones, successes, stage=0, t=0):
        model.num_timesteps = t
        cb.locals = {
            "dones": np.array(dones),
            "infos": [{"rmtl/success": s, "rmtl/curriculum_stage": stage} for s in successes],
        }
        cb.on_step()

    step([False, True], [False, False], t=2)
    assert cur.stage_index == 0 and rs.episodes == 1 and venv.calls == []
    step([True, False], [True, False], t=4)  # 2 episodes at stage 0, last 2 = F, T -> advance
    assert cur.stage_index == 1 and advanced == [(1, 4)]
    assert venv.calls == [("set_difficulty_range", (0.9, 1.0, 1))]
    assert rs.episodes == 2 and rs.successes == 1
    assert rs.to_dict()["recent_success"] == [False, True]
    assert RunState(**rs.to_dict()).recent_success.maxlen == 100  # round trip through a checkpoint


def test_periodic_callback_fires_once_per_period_after_the_update():
    rs = RunState(next_checkpoint=100)
    fired = []
    cb = PeriodicCallback(100, rs, "next_checkpoint", fired.append)
    model = FakeModel(FakeVenv())
    cb.init_callback(model)
    for t in (0, 64, 128, 192, 256, 320):
        model.num_timesteps = t
        cb.on_rollout_start()
    # the first rollout start at or past each multiple of 100
    assert fired == [128, 256, 320]
    assert rs.next_checkpoint == 400


def test_progress_bars_write_a_line_per_30_s_into_a_log_file_and_live_on_a_terminal(monkeypatch):
    import sys

    from rmtl.run.logs import bar_interval

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert bar_interval() == 30.0
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert bar_interval() == 0.5
