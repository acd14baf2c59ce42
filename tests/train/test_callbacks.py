import numpy as np
import pytest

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


# -- a parked worker ---------------------------------------------------------------------------
def _rows(n, step=2048, grasp=0.95, roll=0.0, start=0):
    return [
        {
            "env_steps": start + (i + 1) * step,
            "share_approach": round((1 - grasp) / 2, 4),
            "share_align": round((1 - grasp) / 2, 4),
            "share_grasp": grasp,
            "rolling_success_100": roll,
        }
        for i in range(n)
    ]


def test_parked_watch_needs_the_whole_window_and_warns_once():
    from rmtl.run.logs import ParkedWatch, parked_stretch

    rows = _rows(60)  # 2,048 to 122,880 env steps
    w = ParkedWatch(min_steps=100_000)
    fired = [r["env_steps"] for r in rows if w.observe(r)]
    # the window spans 100,000 steps first at row 50 (102,400 - 2,048): one warning, there
    assert fired == [102_400]
    s = w.stretch
    assert s["micro_task"] == "grasp" and s["to_step"] == 122_880
    # one row at or before the window's start is kept: 22,528 <= 122,880 - 100,000 < 24,576
    assert s["from_step"] == 22_528 and s["share"] == pytest.approx(0.95)
    assert "\n" not in w.message() and "parked in grasp: 95%" in w.message()
    assert parked_stretch(rows) == s
    assert parked_stretch(rows[:48]) is None  # 98,304 - 2,048 < 100,000


def test_parked_watch_thresholds_by_hand():
    from rmtl.run.logs import parked_stretch

    # mean share 0.875 over the window (0.95 and 0.80 alternating): below 0.9
    mixed = _rows(60)
    for r in mixed[1::2]:
        r["share_grasp"] = 0.80
    assert parked_stretch(mixed) is None
    # one lucky success in a hundred episodes is still parked, three are not
    assert parked_stretch(_rows(60, roll=0.01)) is not None
    assert parked_stretch(_rows(60, roll=0.03)) is None
    # no finished episode yet (NaN / None): never parked
    assert parked_stretch(_rows(60, roll=float("nan"))) is None
    assert parked_stretch(_rows(60, roll=None)) is None


def test_parked_watch_rearms_after_a_stretch_out_of_it():
    from rmtl.run.logs import ParkedWatch

    rows = _rows(60) + _rows(10, roll=0.2, start=122_880) + _rows(60, start=143_360)
    w = ParkedWatch()
    fired = [r["env_steps"] for r in rows if w.observe(r)]
    # again once the last success row (143,360) has left the window: its first row must be the
    # next one, 145,408, which is the window's start from 245,408 on -> the row at 245,760
    assert fired == [102_400, 245_760]


def test_a_parked_run_warns_once_and_not_again_after_resume(tmp_path, monkeypatch, capsys):
    """The warning comes from training itself; a resumed run replays its earlier metrics rows, so
    the stretch it was parked in before the resume is not warned about again."""
    import functools

    import yaml

    from rmtl.config.load import load_config
    from rmtl.run.logs import ParkedWatch
    from rmtl.train import callbacks
    from rmtl.train.run import run_training
    from tests.train.test_train import TINY

    # every row with a finished episode is "parked" at these thresholds
    watch = functools.partial(ParkedWatch, share=0.0, success=1.0, min_steps=0)
    monkeypatch.setattr(callbacks, "ParkedWatch", watch)
    cfg = load_config("oracle", [*TINY, f"run.out_dir={tmp_path}", "run.name=run"])
    run_training(cfg, argv=["test"])
    err = capsys.readouterr().err
    assert err.count("rmtl: warning: the worker is parked in ") == 1
    run = tmp_path / "run"
    conf = yaml.safe_load((run / "config.yaml").read_text())
    conf["run"]["total_steps"] = 240
    (run / "config.yaml").write_text(yaml.safe_dump(conf))
    run_training(resume_dir=run)
    assert "parked" not in capsys.readouterr().err
