"""End-to-end training with tiny budgets, checkpoints, resume, interruption, eval pairing."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from rmtl.cli import main as cli_main
from rmtl.config.load import load_config
from rmtl.run import checkpoint as ck
from rmtl.train.run import run_training
from rmtl.train.stage1 import Stage1Trainer

TINY = [
    "env.n_envs=2",
    "env.vec_env=dummy",
    "ppo.n_steps=40",
    "ppo.batch_size=40",
    "ppo.n_epochs=2",
    "ppo.net_arch=[32,32]",
    "run.total_steps=160",
    "run.checkpoint_every=80",
    "run.progress=false",
    "run.tensorboard=false",
    "eval.every_steps=80",
    "eval.episodes=2",
    "eval.n_envs=2",
]
TINY_VLM = ["render.views=[front,close_up]", "vlm.image_size=32"]


def tiny(preset, tmp_path, *extra):
    over = [*TINY, f"run.out_dir={tmp_path}", "run.name=run", *extra]
    if preset in ("smoke",) or preset.startswith("ablations/"):
        over += TINY_VLM if "wide_view" not in preset else ["vlm.image_size=32"]
    if preset.startswith("ablations/") or preset.startswith("paper/"):
        over += ["vlm.model=PE-Core-T-16-384", "vlm.pretrained=null", "vlm.device=cpu"]
    return load_config(preset, over)


def rows(path):
    return [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()]


def test_a_run_records_edits_beyond_its_commit(tmp_path):
    """meta.json's git_changes: a clean checkout says so; an uncommitted edit is marked dirty
    with a hash of the diff, and another edit gives another hash. Outside a checkout: None."""
    import subprocess

    from rmtl.train.run import git_changes, git_commit

    def git(*a):
        subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)

    assert git_changes(tmp_path) is None and git_commit(tmp_path) is None
    git("init", "-q")
    (tmp_path / "f.py").write_text("x = 1\n")
    git("add", "f.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    assert len(git_commit(tmp_path)) == 40
    assert git_changes(tmp_path) == {"dirty": False, "diff_sha1": None}
    (tmp_path / "f.py").write_text("x = 2\n")
    one = git_changes(tmp_path)
    (tmp_path / "f.py").write_text("x = 3\n")
    two = git_changes(tmp_path)
    assert one["dirty"] and two["dirty"] and one["diff_sha1"] != two["diff_sha1"]


def test_smoke_preset_through_the_cli(tmp_path, capsys):
    over = [*TINY, *TINY_VLM, f"run.out_dir={tmp_path}", "run.name=run", "env.vec_env=subproc"]
    rc = cli_main(["train", "smoke", *sum((["--set", o] for o in over), [])])
    assert rc == 0
    out = capsys.readouterr().out
    run = tmp_path / "run"
    assert "checkpoint:" in out and str(run) in out
    for name in (
        "config.yaml",
        "meta.json",
        "metrics.jsonl",
        "metrics.csv",
        "eval.jsonl",
        "success_curve.png",
    ):
        assert (run / name).exists(), name
    meta = json.loads((run / "meta.json").read_text())
    assert meta["rmtl_version"] and "command" in meta
    # what can change a run's numbers besides its commit: edits not committed, package versions
    from importlib.metadata import version

    assert meta["packages"]["torch"] == version("torch")
    assert meta["packages"]["stable-baselines3"] == version("stable-baselines3")
    # and the machine: floats differ in their last bits between CPUs
    import torch

    machine = meta["machine"]
    assert machine["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert machine["arch"] and machine["cpus"] >= 1 and "gpu" in machine
    changes = meta["git_changes"]
    if meta["git_commit"] is not None:
        assert isinstance(changes["dirty"], bool)
        assert (changes["diff_sha1"] is None) == (not changes["dirty"])
    m = rows(run / "metrics.jsonl")
    assert [r["env_steps"] for r in m] == [80, 160]
    for key in (
        "steps_per_s",
        "curriculum_stage",
        "share_approach",
        "raw_reward_mean",
        "shaped_mean",
        "approx_kl",
        "reward_s",
        "render_cpu_s",
    ):
        assert key in m[-1]
    assert m[-1]["render_cpu_s"] > 0 and m[-1]["reward_s"] > 0
    assert 0.0 <= m[-1]["shaped_mean"] + 1 <= 1.0
    ev = rows(run / "eval.jsonl")
    assert ev and ev[-1]["difficulty"] == 1.0 and ev[-1]["episodes"] == 2
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["env"]["n_envs"] == 2 and saved["vlm"]["pretrained"] is None


@pytest.mark.parametrize(
    "preset",
    [
        "oracle",
        "dense",
        "ablations/single_prompt_wide_view",
        "ablations/plain_ppo",
        "ablations/no_curriculum",
    ],
)
def test_preset_families_train(preset, tmp_path):
    cfg = tiny(preset, tmp_path)
    summary = run_training(cfg, argv=["test"])
    assert summary["env_steps"] == 160 and not summary["interrupted"]
    m = rows(tmp_path / "run" / "metrics.jsonl")
    assert len(m) == 2
    if preset == "ablations/no_curriculum":  # its one stage: d = 1 from the start
        assert m[-1]["curriculum_stage"] == 0 and cfg.curriculum.stages[0].d_range == (1.0, 1.0)
    if preset in ("oracle", "dense"):
        assert m[-1]["render_cpu_s"] == 0  # no rendering for state rewards
        assert -1.0 <= m[-1]["raw_reward_mean"] <= 0.0
    state = ck.read_state(ck.latest_checkpoint(tmp_path / "run"))
    assert state["env_steps"] == 160


def test_resume_restores_everything(tmp_path):
    cfg = tiny("oracle", tmp_path, "eval.every_steps=0", "run.keep_checkpoints=5")
    run_training(cfg, argv=["test"])
    run = tmp_path / "run"
    ckpt = ck.latest_checkpoint(run)
    saved = ck.read_state(ckpt)
    ref = ck.load_checkpoint_for_eval(run)[1]
    trainer = Stage1Trainer(cfg, run, resume=True)
    try:
        trainer.setup()
        assert trainer.model.num_timesteps == saved["env_steps"] == 160
        assert trainer.curriculum.state_dict() == saved["curriculum"]
        assert trainer.run_state.episodes == saved["run_state"]["episodes"]
        assert trainer.run_state.resumes == 1
        np.testing.assert_array_equal(
            trainer.stack.reward.phase_counts, saved["reward"]["phase_counts"]
        )
        opt_a = trainer.model.policy.optimizer.state_dict()
        opt_b = ref.policy.optimizer.state_dict()
        assert opt_a["state"].keys() == opt_b["state"].keys() and opt_a["state"]
        for k in opt_a["state"]:
            for name in ("exp_avg", "exp_avg_sq", "step"):
                torch.testing.assert_close(opt_a["state"][k][name], opt_b["state"][k][name])
        for pa, pb in zip(trainer.model.policy.parameters(), ref.policy.parameters()):
            torch.testing.assert_close(pa, pb)
        obs_rms, _ = ck.load_obs_rms(ckpt)
        for key, rms in obs_rms.items():
            np.testing.assert_array_equal(trainer.stack.normalize.obs_rms[key].mean, rms.mean)
            assert trainer.stack.normalize.obs_rms[key].count == rms.count
        # and it keeps training from there
        trainer.cfg.run.total_steps = 240
        summary = trainer.train()
        assert summary["env_steps"] == 240
    finally:
        trainer.close()
    assert [r["env_steps"] for r in rows(run / "metrics.jsonl")] == [80, 160, 240]


def _spawn(tmp_path, *extra):
    over = [
        "env.n_envs=2",
        "ppo.n_steps=40",
        "ppo.batch_size=40",
        "ppo.n_epochs=1",
        "ppo.net_arch=[32,32]",
        "run.total_steps=1000000",
        "run.progress=false",
        "run.tensorboard=false",
        "eval.every_steps=0",
        f"run.out_dir={tmp_path}",
        "run.name=run",
        *extra,
    ]
    cmd = [
        sys.executable,
        "-m",
        "rmtl.cli",
        "train",
        "oracle",
        *sum((["--set", o] for o in over), []),
    ]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def _wait_for(pred, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.2)
    return False


def _resume(run, total=None, edit=None):
    """Raise the saved budget to ``total`` (and apply ``edit(cfg)``) and resume through the CLI
    in a new process."""
    p = run / "config.yaml"
    cfg = yaml.safe_load(p.read_text())
    if total is not None:
        cfg["run"]["total_steps"] = total
    if edit is not None:
        edit(cfg)
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))
    res = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "train", "--resume", str(run)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_resume_continues(tmp_path):
    proc = _spawn(tmp_path, "run.checkpoint_every=0")
    run = tmp_path / "run"
    assert _wait_for(
        lambda: (run / "metrics.jsonl").exists() and len(rows(run / "metrics.jsonl")) >= 3
    )
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "SIGTERM received" in err and "interrupted at" in out
    ckpt = ck.latest_checkpoint(run)
    state = ck.read_state(ckpt)
    assert state["env_steps"] >= 240  # it stops within a rollout, at whatever step it was
    res = _resume(run, state["env_steps"] + 80)
    assert f"env step {state['env_steps']}" in res.stdout
    # the message counts stages from 1 and names the 0-based index metrics.jsonl logs
    stage = state["curriculum"]["stage_index"]
    n = len(state["curriculum"]["stages"])
    assert f"curriculum stage {stage + 1} of {n}, curriculum_stage {stage} in" in res.stdout
    assert ck.read_state(ck.latest_checkpoint(run))["env_steps"] > state["env_steps"]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_to_the_whole_process_group_saves_a_checkpoint(tmp_path, sig):
    """`timeout`, Slurm, Kubernetes and a closed terminal signal every process of the job: the
    env worker processes must outlive the learner's checkpoint (they died first, and with them
    the checkpoint, before the fix)."""
    import os

    proc = _spawn(tmp_path, "run.checkpoint_every=0", "env.vec_env=subproc")
    run = tmp_path / "run"
    assert _wait_for(
        lambda: (run / "metrics.jsonl").exists() and len(rows(run / "metrics.jsonl")) >= 3
    )
    os.killpg(proc.pid, sig)
    # supervisors repeat it: the save of the first, and the exit after it, must go on (a second
    # SIGTERM during the save, or between the save and the exit, used to kill the process)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert f"{sig.name} received" in err and "interrupted at" in out
    assert "Traceback" not in err, err[-2000:]
    state = ck.read_state(ck.latest_checkpoint(run))
    assert state["env_steps"] >= 240
    res = _resume(run, state["env_steps"] + 80)
    assert f"env step {state['env_steps']}" in res.stdout


@pytest.mark.slow
def test_sigkill_resumes_from_last_periodic_checkpoint(tmp_path):
    proc = _spawn(tmp_path, "run.checkpoint_every=160")
    run = tmp_path / "run"

    def past_checkpoint():
        c = ck.latest_checkpoint(run)
        m = run / "metrics.jsonl"
        return (
            c is not None
            and m.exists()
            and rows(m)[-1]["env_steps"] > ck.read_state(c)["env_steps"]
        )

    assert _wait_for(past_checkpoint)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    ckpt = ck.latest_checkpoint(run)
    step = ck.read_state(ckpt)["env_steps"]
    before = [r for r in rows(run / "metrics.jsonl") if r["env_steps"] <= step]
    assert rows(run / "metrics.jsonl")[-1]["env_steps"] > step  # work after the checkpoint is lost
    res = _resume(run, step + 80)
    assert f"from {ckpt.name} (env step {step}" in res.stdout
    after = rows(run / "metrics.jsonl")
    assert after[: len(before)] == before  # nothing before the checkpoint is lost
    assert [r["env_steps"] for r in after[len(before) :]] == [step + 80]


class RecordingPolicy:
    def __init__(self, kind):
        self.kind, self.seen = kind, []
        self.rng = np.random.default_rng(0)

    def predict(self, obs, deterministic=True):
        self.seen.append(obs["observation"].copy())
        n = len(obs["observation"])
        a = np.zeros((n, 4)) if self.kind == "zeros" else self.rng.uniform(-1, 1, (n, 4))
        return a, None


def test_eval_pairs_initial_states_across_policies():
    from rmtl.eval.evaluate import evaluate

    cfg = load_config("oracle")
    starts = []
    for kind in ("zeros", "random"):
        pol = RecordingPolicy(kind)
        res, _ = evaluate(pol, cfg, None, episodes=3, seed=7, difficulty=1.0, n_envs=1)
        assert res.episodes == 3 and res.success_rate == 0.0
        assert res.episode_success == [False] * 3 and "episode_success" not in res.to_dict()
        starts.append(np.array([pol.seen[i][0] for i in (0, 40, 80)]))  # 40-step episodes
    np.testing.assert_array_equal(starts[0], starts[1])
    assert not np.allclose(starts[0][0], starts[0][1])


def test_eval_on_step_sees_every_step_of_each_episode_in_order():
    from rmtl.eval.evaluate import evaluate

    cfg = load_config("oracle")
    seen = []
    res, _ = evaluate(
        RecordingPolicy("zeros"), cfg, None, episodes=3, seed=7, difficulty=1.0, n_envs=2,
        on_step=lambda ep, info: seen.append((ep, info["rmtl/phase"])),
    )  # fmt: skip
    eps = [e for e, _ in seen]
    assert sorted(set(eps)) == [0, 1, 2] and all(eps.count(e) == 40 for e in range(3))
    assert len(seen) == round(res.mean_episode_length * 3)  # 40-step episodes, no extra steps


def test_wilson_interval():
    from rmtl.eval.evaluate import wilson_interval

    lo, hi = wilson_interval(94, 100)
    assert lo == pytest.approx(0.875, abs=2e-3) and hi == pytest.approx(0.972, abs=2e-3)
    assert wilson_interval(0, 10)[0] == 0.0


def test_eval_cli_on_a_run(tmp_path, capsys):
    cfg = tiny("oracle", tmp_path, "eval.every_steps=0")
    run_training(cfg, argv=["test"])
    out_json = tmp_path / "ev.json"
    rc = cli_main(["eval", str(tmp_path / "run"), "--episodes", "4", "--json", str(out_json)])
    assert rc == 0
    d = json.loads(out_json.read_text())
    assert d["episodes"] == 4 and d["privileged_reward"] is True
    assert "PRIVILEGED" in capsys.readouterr().out


def test_train_refuses_to_overwrite_a_run(tmp_path):
    cfg = tiny("oracle", tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x").write_text("")
    from rmtl.errors import RmtlError

    with pytest.raises(RmtlError, match="exists"):
        run_training(cfg, argv=["test"])


@pytest.mark.parametrize("preset", ["oracle", "smoke"])
def test_resume_is_the_same_as_training_straight_through(preset, tmp_path):
    """Stopped at 160 env steps with episodes in flight (episode lengths do not divide the
    rollouts) and resumed, training continues exactly as if it had never stopped."""
    # (a linear schedule would differ: it anneals over each run's own budget)
    common = ["eval.every_steps=0", "run.checkpoint_every=0", "ppo.lr_schedule=constant"]
    if preset == "smoke":
        common += ["env.max_episode_steps=30"]  # episodes straddle the rollout boundaries
    else:
        common += ["env.max_episode_steps=35"]
    straight = tiny(preset, tmp_path / "a", *common, "run.total_steps=240")
    run_training(straight, argv=["test"])
    part = tiny(preset, tmp_path / "b", *common, "run.total_steps=160")
    run_training(part, argv=["test"])
    ep = ck.read_episodes(ck.latest_checkpoint(tmp_path / "b" / "run"))
    assert any(s["steps"] > 0 for s in ep["reward"]["envs"])  # it stopped mid-episode
    _set_budget(tmp_path / "b" / "run", 240)
    run_training(resume_dir=tmp_path / "b" / "run")
    a = ck.load_checkpoint_for_eval(tmp_path / "a" / "run")[1]
    b = ck.load_checkpoint_for_eval(tmp_path / "b" / "run")[1]
    assert a.num_timesteps == b.num_timesteps == 240
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    ma = rows(tmp_path / "a" / "run" / "metrics.jsonl")
    mb = rows(tmp_path / "b" / "run" / "metrics.jsonl")
    for key in ("raw_reward_mean", "reward_mean", "episodes", "share_approach"):
        assert [r[key] for r in ma] == [r[key] for r in mb], key


def test_a_finished_run_resumed_with_a_raised_budget_evaluates_each_step_once(tmp_path):
    """The run's last evaluation (at its budget, an eval step) is recorded in the checkpoint, so
    a resume with a raised budget does not write a second row for that step."""
    run_training(tiny("oracle", tmp_path), argv=["test"])  # evaluates at 80 and 160
    run = tmp_path / "run"
    assert [r["env_steps"] for r in rows(run / "eval.jsonl")] == [80, 160]
    _set_budget(run, 240)
    run_training(resume_dir=run)
    assert [r["env_steps"] for r in rows(run / "eval.jsonl")] == [80, 160, 240]


def _set_budget(run, total):
    p = run / "config.yaml"
    cfg = yaml.safe_load(p.read_text())
    cfg["run"]["total_steps"] = total
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))


def test_a_run_driven_from_another_thread_trains_and_stops_with_a_checkpoint(tmp_path):
    """Off the main thread (a Ray Tune function trainable, a notebook executor) no signal handler
    can be installed; the run still trains, and request_stop() ends it with a checkpoint."""
    import threading

    from rmtl.train.run import new_run_dir

    cfg = tiny("oracle", tmp_path, "run.total_steps=100000", "run.checkpoint_every=0")
    trainer = Stage1Trainer(cfg, new_run_dir(cfg)[0])
    out, errors = {}, []

    def run():
        try:
            trainer.setup()
            out["summary"] = trainer.train()
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            errors.append(exc)
        finally:
            trainer.close()

    t = threading.Thread(target=run)
    t.start()
    deadline = time.time() + 120
    while time.time() < deadline and (trainer.model is None or trainer.model.num_timesteps < 160):
        time.sleep(0.05)
    trainer.request_stop()
    t.join(timeout=120)
    assert not errors, errors
    summary = out["summary"]
    assert summary["interrupted"] and 160 <= summary["env_steps"] < 100000
    assert (
        ck.read_state(ck.latest_checkpoint(tmp_path / "run"))["env_steps"] == summary["env_steps"]
    )
