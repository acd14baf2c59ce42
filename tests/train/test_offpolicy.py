"""The off-policy worker (``worker.algo: sac | tqc``): the same env stack as PPO's, a replay buffer
in every checkpoint, exact resume (also after SIGKILL), overlapped scoring bit-identical to the
synchronous path, and its refusals."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

from rmtl.cli import main as cli_main
from rmtl.config.load import load_config
from rmtl.errors import ConfigError
from rmtl.run import checkpoint as ck
from rmtl.train.callbacks import TIMING_COLUMNS
from rmtl.train.run import run_training
from tests.train.test_stage2 import S2
from tests.train.test_train import _resume, _set_budget, _wait_for, rows

TINY_OFF = [
    "env.n_envs=2",
    "env.vec_env=dummy",
    "env.max_episode_steps=35",  # episodes straddle the checkpoint
    "offpolicy.net_arch=[32,32]",
    "offpolicy.batch_size=32",
    "offpolicy.learning_starts=40",
    "offpolicy.buffer_size=2000",
    "offpolicy.log_every=40",
    "run.checkpoint_every=0",
    "run.progress=false",
    "run.tensorboard=false",
    "eval.every_steps=0",
]


def tiny_off(preset, out, *extra):
    return load_config(preset, [*TINY_OFF, f"run.out_dir={out}", "run.name=run", *extra])


def _weights(run):
    """Every tensor of the checkpoint's worker (actor, critics, targets, optimisers, log alpha)
    and its replay buffer."""
    ckpt = ck.latest_checkpoint(run)
    return ck.read_policy(ckpt), ck._read_tree(ckpt, "replay")


def _assert_same(x, y, path="x"):
    if isinstance(x, dict):
        assert x.keys() == y.keys(), path
        for k in x:
            _assert_same(x[k], y[k], f"{path}.{k}")
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), path
        for i, (u, v) in enumerate(zip(x, y)):
            _assert_same(u, v, f"{path}.{i}")
    elif isinstance(x, torch.Tensor):
        torch.testing.assert_close(x, y, rtol=0, atol=0, msg=path)
    else:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=path)


def _metrics(run):
    return [
        {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows(run / "metrics.jsonl")
    ]


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_resume_with_the_replay_buffer_is_the_same_as_training_straight_through(algo, tmp_path):
    common = [f"worker.algo={algo}"]
    run_training(tiny_off("sac/oracle", tmp_path / "a", *common, "run.total_steps=240"), argv=["t"])
    run_training(tiny_off("sac/oracle", tmp_path / "b", *common, "run.total_steps=160"), argv=["t"])
    b = tmp_path / "b" / "run"
    ckpt = ck.latest_checkpoint(b)
    replay = ck._read_tree(ckpt, "replay")
    assert replay["rewards"].shape == (80, 2) and replay["pos"] == 80  # 160 transitions, 2 envs
    assert any(s["steps"] > 0 for s in ck.read_episodes(ckpt)["reward"]["envs"])  # mid-episode
    _set_budget(b, 240)
    run_training(resume_dir=b)
    a = tmp_path / "a" / "run"
    _assert_same(_weights(a), _weights(b))
    assert _metrics(a) == _metrics(b)
    blob = ck.read_policy(ck.latest_checkpoint(a))
    assert {"actor.optimizer", "critic.optimizer", "ent_coef_optimizer"} <= set(blob["optimizers"])
    assert "log_ent_coef" in blob["variables"]


def test_sigkill_then_resume_continues_bit_identically(tmp_path):
    over = [*TINY_OFF, "run.checkpoint_every=160", "run.total_steps=100000"]
    straight = tiny_off(
        "sac/oracle", tmp_path / "a", "run.checkpoint_every=160", "run.total_steps=320"
    )
    run_training(straight, argv=["t"])
    cmd = [sys.executable, "-m", "rmtl.cli", "train", "sac/oracle"]
    for o in [*over, f"run.out_dir={tmp_path / 'b'}", "run.name=run"]:
        cmd += ["--set", o]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    run = tmp_path / "b" / "run"

    def past_first_checkpoint():
        m = run / "metrics.jsonl"
        return ck.list_checkpoints(run) and m.exists() and rows(m)[-1]["env_steps"] > 200

    try:
        assert _wait_for(past_first_checkpoint, timeout=240)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    assert ck.read_state(ck.latest_checkpoint(run))["env_steps"] == 160
    _resume(run, 320)
    _assert_same(_weights(tmp_path / "a" / "run"), _weights(run))
    assert _metrics(tmp_path / "a" / "run") == _metrics(run)


def test_overlapped_scoring_off_policy_is_bit_identical(tmp_path, monkeypatch):
    """The surrogate's scores on the background thread: no transition is sampled while its
    reward is a placeholder, and the run is the synchronous one, bit for bit."""
    from rmtl.rewards.buffer import DeferredReplayBuffer

    made_final = []
    finalize = DeferredReplayBuffer.finalize_rewards

    def counting(self):
        made_final.append(len(self._pending))
        finalize(self)

    monkeypatch.setattr(DeferredReplayBuffer, "finalize_rewards", counting)
    common = ["run.total_steps=200", "run.checkpoint_every=0"]
    run_training(
        tiny_off("sac/surrogate", tmp_path / "s", *common, "vlm.overlap=false"), argv=["t"]
    )
    run_training(tiny_off("sac/surrogate", tmp_path / "o", *common, "vlm.overlap=true"), argv=["t"])
    s, o = tmp_path / "s" / "run", tmp_path / "o" / "run"
    _assert_same(_weights(s), _weights(o))
    assert _metrics(s) == _metrics(o)
    assert (
        sum(made_final) == 100
    )  # every transition of the overlapped run had its reward made final


def test_the_deferred_replay_buffer_finalizes_before_every_sample():
    from gymnasium import spaces

    from rmtl.rewards.buffer import DeferredReplayBuffer

    class Source:
        overlapped, step_id, asked = True, 0, []

        def final_rewards(self, ids):
            self.asked.append(list(ids))
            return np.array([[10.0 * i, 10.0 * i + 1] for i in ids])

    obs = spaces.Dict({"o": spaces.Box(-1, 1, (2,))})
    buf = DeferredReplayBuffer(16, obs, spaces.Box(-1, 1, (1,)), n_envs=2)
    buf.source = src = Source()
    for step in (1, 2, 3):
        src.step_id = step
        o = {"o": np.zeros((2, 2), np.float32)}
        buf.add(o, o, np.zeros((2, 1)), np.zeros(2), np.zeros(2), [{}, {}])
    buf.sample(4)
    assert src.asked == [[1, 2, 3]]
    np.testing.assert_array_equal(buf.rewards[:3], [[10, 11], [20, 21], [30, 31]])
    buf.sample(4)
    assert src.asked == [[1, 2, 3]]  # nothing pending: not asked again


def test_offpolicy_presets_load_and_eval_reads_the_worker(tmp_path, capsys):
    for preset in (
        "sac/oracle",
        "sac/surrogate",
        "sac/zero_signal",
        "sac/pick_place/oracle",
        "sac/pick_place/surrogate",
        "sac/pick_place/zero_signal",
        "sac/push/oracle",
    ):
        cfg = load_config(preset)
        assert cfg.worker.algo == "sac" and cfg.privileged
    # under SAC banded's zero-signal control learns (measured): the sac surrogates are calibrated
    assert load_config("sac/surrogate").shaping.mode == "calibrated"
    assert load_config("sac/pick_place/zero_signal").shaping.mode == "calibrated"
    assert load_config("sac/push/oracle").task == "fetch_push"
    run_training(tiny_off("sac/oracle", tmp_path, "run.total_steps=120"), argv=["t"])
    assert cli_main(["eval", str(tmp_path / "run"), "--episodes", "2"]) == 0
    assert "PRIVILEGED" in capsys.readouterr().out


@pytest.mark.parametrize(
    "over, match",
    [
        (["worker.algo=ddpg"], "worker.algo"),
        (["ppo.n_epochs=3"], r"ppo\.n_epochs: a ppo key.*worker.algo is sac"),
        (["worker.algo=ppo", "offpolicy.tau=0.1"], r"offpolicy\.tau: a sac/tqc key"),
        (["selector.kind=manager"], "manager"),
    ],
)
def test_bad_worker_settings_are_one_line(over, match):
    with pytest.raises(ConfigError, match=match):
        load_config("sac/oracle", over)


def test_cli_bad_worker_key_is_exit_2_with_one_line(capsys):
    assert cli_main(["config", "sac/oracle", "--set", "ppo.clip_range=0.3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ppo.clip_range" in err and "sac" in err


def test_resume_under_another_algorithm_is_refused(tmp_path, capsys):
    run_training(tiny_off("sac/oracle", tmp_path, "run.total_steps=80"), argv=["t"])
    run = tmp_path / "run"
    capsys.readouterr()
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["worker"]["algo"] = "tqc"  # edited by hand: --resume takes no --set
    (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert cli_main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a sac worker" in err[0] and "worker.algo: tqc" in err[0]


def test_the_replay_buffer_holds_each_step_s_shaped_reward_as_given(tmp_path, monkeypatch):
    """The documented choice: a transition keeps the reward shaped when its step was taken (with
    that moment's calibration and the episode's history), never re-shaped at sampling."""
    from rmtl.rewards.vec_reward import VecRewardWrapper

    given = []
    finish = VecRewardWrapper._finish

    def recording(self, step, raw, extras):
        out = finish(self, step, raw, extras)
        given.append(np.array(out, dtype=np.float32))
        return out

    monkeypatch.setattr(VecRewardWrapper, "_finish", recording)
    cfg = tiny_off("sac/surrogate", tmp_path, "run.total_steps=120", "shaping.mode=calibrated")
    run_training(cfg, argv=["t"])
    replay = _weights(tmp_path / "run")[1]
    np.testing.assert_array_equal(replay["rewards"], np.stack(given))
    assert len(np.unique(replay["rewards"])) > 10  # shaped values, not a constant placeholder


# -- Stage 2 over an off-policy worker: the manager over the worker, frozen ---------------------

S2_OFF = [
    *S2,  # test_stage2's tiny Stage 2
    "selector.baseline=value",
    "stage2.update_every=30",  # 60 env steps per manager update (2 envs)
]


@pytest.fixture(scope="module")
def sac_worker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sac_worker")
    run_training(tiny_off("sac/oracle", tmp, "run.total_steps=120"), argv=["t"])
    return tmp / "run"


def _s2_off(worker, out, *extra):
    from rmtl.train.stage2 import stage2_config

    sets = [*S2_OFF, f"run.out_dir={out}", "run.name=s2", *extra]
    return stage2_config("stage2", worker, sets)[0]


def test_stage2_over_a_sac_worker_trains_the_manager_and_leaves_the_worker_bit_identical(
    sac_worker, tmp_path, capsys
):
    cfg = _s2_off(sac_worker, tmp_path, "run.total_steps=240")
    assert cfg.worker.algo == "sac" and cfg.selector.kind == "manager"
    assert cfg.offpolicy.gradient_steps == 0 and cfg.offpolicy.learning_starts == 0
    assert cfg.stage2.freeze_steps == 240 and cfg.offpolicy.buffer_size == 120
    run_training(cfg, argv=["t"])
    run = tmp_path / "s2"
    before = ck.read_policy(ck.latest_checkpoint(sac_worker))["policy"]
    after = ck.read_policy(ck.latest_checkpoint(run))["policy"]
    assert before.keys() == after.keys() and any(k.startswith("critic_target") for k in after)
    for k in before:  # actor, critics and target critics: not one bit moved
        torch.testing.assert_close(after[k], before[k], rtol=0, atol=0, msg=k)
    m = rows(run / "metrics.jsonl")
    updates = [r for r in m if r.get("manager_segments")]
    assert len(updates) >= 3  # a REINFORCE step per 60 env steps (rows every 40: some repeat)
    assert all(r["worker_frozen"] == 1 for r in m if "worker_frozen" in r)
    s2 = ck.read_tree(ck.latest_checkpoint(run), "stage2")
    assert s2["learner"]["updates"] == 4  # at 60, 120, 180, 240
    assert cli_main(["eval", str(run), "--episodes", "2", "--n-envs", "2"]) == 0
    assert "agreement with the rule" in capsys.readouterr().out


def test_stage2_over_a_sac_worker_resumes_exactly_from_inside_a_manager_window(
    sac_worker, tmp_path
):
    a = _s2_off(sac_worker, tmp_path / "a", "run.total_steps=240")
    run_training(a, argv=["t"])
    b = _s2_off(sac_worker, tmp_path / "b", "run.total_steps=160")  # 160: inside 120..180
    run_training(b, argv=["t"])
    rb = tmp_path / "b" / "s2"
    assert len(ck.read_tree(ck.latest_checkpoint(rb), "stage2")["window"]["choice"]) > 0
    _set_budget(rb, 240)
    run_training(resume_dir=rb)
    ca, cb = ck.latest_checkpoint(tmp_path / "a" / "s2"), ck.latest_checkpoint(rb)
    _assert_same(ck.read_tree(ca, "selector")["net"], ck.read_tree(cb, "selector")["net"])
    la, lb = ck.read_tree(ca, "stage2")["learner"], ck.read_tree(cb, "stage2")["learner"]
    _assert_same(la, lb)
    assert _metrics(tmp_path / "a" / "s2") == _metrics(rb)


@pytest.mark.parametrize(
    "over, match",
    [
        (["stage2.freeze_steps=100", "run.total_steps=200"], "stage2.freeze_steps: 100 is below"),
        (["offpolicy.gradient_steps=1"], "offpolicy.gradient_steps: Stage 2 over a sac worker"),
    ],
)
def test_fine_tuning_an_off_policy_worker_is_one_line(sac_worker, tmp_path, capsys, over, match):
    sets = [*S2_OFF, f"run.out_dir={tmp_path}", *over]
    argv = ["train", "stage2", "--worker", str(sac_worker), *sum((["--set", s] for s in sets), [])]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0] and "PPO worker" in err[0], err
    assert not any(tmp_path.iterdir())  # nothing left behind


# -- offpolicy.replay_reward: stored | relevel --------------------------------------------------


def test_relevel_samples_every_reward_under_the_calibration_of_now(tmp_path, monkeypatch):
    """Before each sample after new rows, every stored reward is its score's level under the
    shaping's calibration of that moment (checked through the scalar shaping functions)."""
    from rmtl.rewards.buffer import DeferredReplayBuffer

    checked = []
    sample = DeferredReplayBuffer.sample

    def checking(self, *args, **kwargs):
        out = sample(self, *args, **kwargs)
        n = self.size()
        if len(checked) < 5 and n > 20 and self._stale is False:
            calib = self.relevel_source.shaper.calibration
            a = calib.offsets()
            lo_level, hi_level = min(a), max(a) + 1.0
            want = np.empty((n, self.n_envs), np.float32)
            for i in range(n):
                for j in range(self.n_envs):
                    k = int(self.columns["phase"][i, j])
                    p = calib.progress(k, float(self.columns["score"][i, j]))
                    level = a[k] + p + float(self.columns["carry"][i, j])
                    nn = min(max((level - lo_level) / (hi_level - lo_level), 0.0), 1.0)
                    s = min(max(nn + float(self.columns["extra"][i, j]) - 1.0, -1.0), 0.0)
                    want[i, j] = np.float32(s) + self.columns["bonus"][i, j]
            np.testing.assert_allclose(self.rewards[:n], want, rtol=0, atol=1e-6)
            checked.append(float(np.abs(self.rewards[:n] - self.columns["given"][:n]).max()))
        return out

    monkeypatch.setattr(DeferredReplayBuffer, "sample", checking)
    cfg = tiny_off(
        "sac/surrogate",
        tmp_path,
        "run.total_steps=200",
        "shaping.mode=calibrated",
        "offpolicy.replay_reward=relevel",
    )
    run_training(cfg, argv=["t"])
    assert len(checked) == 5 and max(checked) > 0  # re-levelled: not the rewards as given
    shifts = [r["replay_relevel_shift"] for r in rows(tmp_path / "run" / "metrics.jsonl")]
    assert shifts and all(s is not None and s >= 0 for s in shifts)


def test_relevel_resumes_exactly_and_stored_runs_log_no_shift(tmp_path):
    common = ["shaping.mode=banded", "offpolicy.replay_reward=relevel", "vlm.overlap=true"]
    run_training(
        tiny_off("sac/surrogate", tmp_path / "a", *common, "run.total_steps=240"), argv=["t"]
    )
    run_training(
        tiny_off("sac/surrogate", tmp_path / "b", *common, "run.total_steps=160"), argv=["t"]
    )
    b = tmp_path / "b" / "run"
    assert "columns" in ck._read_tree(ck.latest_checkpoint(b), "replay")
    _set_budget(b, 240)
    run_training(resume_dir=b)
    a = tmp_path / "a" / "run"
    _assert_same(_weights(a), _weights(b))
    assert _metrics(a) == _metrics(b)
    run_training(tiny_off("sac/surrogate", tmp_path / "s", "run.total_steps=80"), argv=["t"])
    assert "replay_relevel_shift" not in rows(tmp_path / "s" / "run" / "metrics.jsonl")[-1]


def test_relevel_of_a_reward_without_a_calibration_is_one_line(capsys):
    assert cli_main(["config", "sac/oracle", "--set", "offpolicy.replay_reward=relevel"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "offpolicy.replay_reward" in err[0] and "oracle" in err[0]


def test_resume_with_a_larger_budget_from_the_command_line(tmp_path, capsys):
    """``rmtl train --resume RUN --set run.total_steps=N`` runs a finished run on to N: the same
    run as one with that budget from the start, config.yaml saying N, and meta.json recording
    the resume (env step, code, old and new budget)."""
    import json

    run_training(tiny_off("sac/oracle", tmp_path / "a", "run.total_steps=240"), argv=["t"])
    run_training(tiny_off("sac/oracle", tmp_path / "b", "run.total_steps=160"), argv=["t"])
    a, b = tmp_path / "a" / "run", tmp_path / "b" / "run"
    capsys.readouterr()
    assert cli_main(["train", "--resume", str(b), "--set", "run.total_steps=240"]) == 0
    assert "run.total_steps: 160 -> 240" in capsys.readouterr().err
    _assert_same(_weights(a), _weights(b))
    assert _metrics(a) == _metrics(b)
    assert yaml.safe_load((b / "config.yaml").read_text())["run"]["total_steps"] == 240
    rec = json.loads((b / "meta.json").read_text())["resumes"]
    assert len(rec) == 1 and rec[0]["env_step"] == 160 and rec[0]["total_steps"] == [160, 240]
    assert "git_commit" in rec[0] and "git_changes" in rec[0] and "machine" in rec[0]
    # a plain resume of the finished run: nothing to train, recorded without a budget change
    assert cli_main(["train", "--resume", str(b)]) == 0
    rec = json.loads((b / "meta.json").read_text())["resumes"]
    assert len(rec) == 2 and rec[1]["env_step"] == 240 and "total_steps" not in rec[1]


@pytest.mark.parametrize(
    "over, says",
    [
        (["run.total_steps=100"], "below env step 160"),
        (["run.seed=3"], "takes only run.total_steps=N"),
        (["run.total_steps=1.5e5"], "whole number"),
        (["run.total_steps=240", "offpolicy.batch_size=64"], "takes only run.total_steps=N"),
    ],
)
def test_resume_refuses_other_settings_and_a_budget_below_its_step(tmp_path, capsys, over, says):
    run_training(tiny_off("sac/oracle", tmp_path, "run.total_steps=160"), argv=["t"])
    run = tmp_path / "run"
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    capsys.readouterr()
    sets = [x for o in over for x in ("--set", o)]
    assert cli_main(["train", "--resume", str(run), *sets]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert says in err[-1] and "Traceback" not in "\n".join(err)
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert after == before  # config.yaml, meta.json, metrics untouched


def test_a_new_budget_says_which_schedules_it_moves():
    from rmtl.train.run import _linear_schedules

    assert _linear_schedules(load_config("sac/oracle")) == []
    cfg = load_config("sac/oracle", ["offpolicy.lr_schedule=linear"])
    assert _linear_schedules(cfg) == ["offpolicy.lr_schedule"]
    assert _linear_schedules(load_config("oracle", ["ppo.lr_schedule=linear"])) == [
        "ppo.lr_schedule"
    ]
