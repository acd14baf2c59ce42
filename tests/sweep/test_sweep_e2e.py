"""`rmtl sweep` end to end on a local Ray instance: interrupted by a SIGTERM to the whole job,
resumed without rerunning the finished trial, reported. And its one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("ray.tune")
pytestmark = pytest.mark.xdist_group("ray")  # one local Ray instance at a time

from rmtl.cli import main  # noqa: E402

SMALL = (
    "{run.threads: 1, env.n_envs: 4, ppo.batch_size: 32, eval.every_steps: 0, "
    "run.checkpoint_every: 320}"
)


def _state(sweep, name):
    p = sweep / "state" / f"{name}.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


@pytest.mark.slow
def test_sigterm_to_the_whole_group_interrupts_the_sweep_and_resume_skips_finished_trials(tmp_path):
    """`timeout`/Slurm/Kubernetes (and Ctrl-C in a terminal) signal every process of the job: the
    driver waits for its running trial to write a checkpoint, marks it interrupted and says how to
    resume (before: the driver died at once, with no state written); `--resume` then finishes
    that trial from its checkpoint and does not rerun the finished one."""
    f = tmp_path / "mini.yaml"
    f.write_text(
        f"out_dir: {tmp_path}\nseeds: [0]\nset: {SMALL}\nresources: {{cpu: 1}}\n"
        "max_concurrent: 2\neval: {episodes: 4, n_envs: 2}\n"
        "trials:\n"
        "  - {name: short, preset: oracle, set: {run.total_steps: 320}}\n"
        "  - {name: long, preset: oracle, set: {run.total_steps: 5000}}\n"
    )
    sweep = tmp_path / "mini"
    cmd = [sys.executable, "-m", "rmtl.cli", "sweep", str(f)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True
    )
    deadline = time.time() + 400
    long_ck = sweep / "trials" / "long-seed0" / "checkpoints"
    while time.time() < deadline and proc.poll() is None:
        done = _state(sweep, "short-seed0").get("status") == "done"
        if done and long_ck.is_dir() and any(long_ck.iterdir()):
            break
        time.sleep(0.5)
    assert proc.poll() is None, proc.stdout.read().decode()[-3000:]
    assert _state(sweep, "long-seed0").get("status") == "running"
    os.killpg(proc.pid, signal.SIGTERM)  # the trial gets it too: no race with its last steps
    out = proc.communicate(timeout=300)[0].decode()
    assert proc.returncode == 130, out[-3000:]
    assert "--resume" in out and "Traceback" not in out, out[-3000:]
    assert _state(sweep, "short-seed0")["status"] == "done"
    assert _state(sweep, "long-seed0")["status"] == "interrupted"
    log_file = sweep / "logs" / "long-seed0.log"
    for _ in range(60):  # the run prints its summary after it let go of its folder
        if "interrupted at" in log_file.read_text():
            break
        time.sleep(0.5)
    log = log_file.read_text()
    assert "SIGTERM received; saving a checkpoint" in log and "interrupted at" in log, log[-2000:]
    assert "Traceback" not in log, log[-2000:]

    res = subprocess.run(
        [*cmd[:-1], str(sweep), "--resume"], capture_output=True, text=True, env=env, timeout=600
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert "1 done, 1 to resume, 0 new" in res.stdout
    short, long = _state(sweep, "short-seed0"), _state(sweep, "long-seed0")
    assert len(short["attempts"]) == 1  # not rerun
    assert len(long["attempts"]) == 2 and long["attempts"][1]["resumed"]
    assert "resuming" in log_file.read_text()
    metrics = (sweep / "trials" / "long-seed0" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(metrics[-1])["env_steps"] >= 5000
    assert (sweep / "report.md").is_file() and (sweep / "success_vs_steps.png").is_file()
    assert "short (PRIVILEGED)" in res.stdout and "long (PRIVILEGED)" in res.stdout


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["sweep", "no_such_sweep"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not found" in err
    assert main(["sweep", str(tmp_path), "--report"]) == 2
    assert "not a sweep directory" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("trials: [{preset: oracle, set: [ppo.learning_rate=.nan]}]\n")
    assert main(["sweep", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "trials[0]" in err and "ppo.learning_rate" in err


def test_max_concurrent_caps_this_session_only(tmp_path, monkeypatch, capsys):
    import yaml

    from rmtl.sweep import run as sweep_run

    seen = []

    def fake_tune(spec, sweep_dir, todo, totals, address):
        seen.append((spec.max_concurrent, len(todo)))
        return True  # as if interrupted: nothing ran

    monkeypatch.setattr(sweep_run, "_run_with_tune", fake_tune)
    f = tmp_path / "mini.yaml"
    f.write_text(
        f"out_dir: {tmp_path}\nseeds: [0, 1]\nset: {SMALL}\n"
        "trials:\n  - {name: a, preset: oracle, set: {run.total_steps: 320}}\n"
    )
    assert main(["sweep", str(f), "--max-concurrent", "1"]) == 130
    assert seen == [(1, 2)]
    stored = yaml.safe_load((tmp_path / "mini" / "sweep.yaml").read_text())
    assert stored["max_concurrent"] is None  # the file's own, not this session's cap
    assert main(["sweep", str(tmp_path / "mini"), "--resume"]) == 130
    assert seen[-1] == (None, 2)
    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "mini"), "--resume", "--max-concurrent", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--max-concurrent 0" in err


def test_only_runs_the_matching_trials_and_the_rest_wait(tmp_path, monkeypatch, capsys):
    from rmtl.sweep import run as sweep_run

    seen = []

    def fake_tune(spec, sweep_dir, todo, totals, address):
        seen.append([t.name for t in todo])
        for t in todo:  # as if each ran to the end
            sweep_run.write_state(sweep_dir, t.name, {"status": "done"})
        return False

    monkeypatch.setattr(sweep_run, "_run_with_tune", fake_tune)
    f = tmp_path / "mini.yaml"
    f.write_text(
        f"out_dir: {tmp_path}\nseeds: [0, 1]\nset: {SMALL}\n"
        "trials:\n  - {name: a, preset: oracle}\n  - {name: b, preset: oracle}\n"
    )
    assert main(["sweep", str(f), "--only", "b-*,a-seed1"]) == 0  # all it chose are done
    assert seen == [["a-seed1", "b-seed0", "b-seed1"]]
    assert "3 of 4 trials done" in capsys.readouterr().out
    sweep = tmp_path / "mini"
    assert main(["sweep", str(sweep), "--resume", "--only", "zzz*"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "matches no trial" in err and "groups: a, b" in err


@pytest.mark.slow
def test_a_relative_worker_path_means_where_the_sweep_was_started(tmp_path):
    """Tune runs each trial in a directory of its own; a Stage-2 trial's `worker: w` (relative,
    as the shipped stage2_seeds sweep writes its workers) must still find ./w."""
    from tests.train.test_stage2 import S2
    from tests.train.test_train import tiny

    from rmtl.train.run import run_training

    run_training(tiny("oracle", tmp_path, "run.name=w", "eval.every_steps=0"), argv=["test"])
    sets = ", ".join(f"{o.split('=')[0]}: {o.split('=')[1]}" for o in S2)
    (tmp_path / "s2.yaml").write_text(
        f"out_dir: sweeps\nseeds: [0]\nset: {{{sets}, run.threads: 1, env.n_envs: 2, "
        "env.vec_env: dummy, ppo.n_steps: 40, ppo.batch_size: 40, run.total_steps: 160, "
        "stage2.freeze_steps: 80}\nresources: {cpu: 1}\neval: {episodes: 2, n_envs: 2}\n"
        "trials:\n  - {name: m, preset: stage2, worker: w}\n"
    )
    res = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "sweep", "s2.yaml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        timeout=600,
    )
    log = tmp_path / "sweeps" / "s2" / "logs" / "m-seed0.log"
    assert res.returncode == 0, (res.stdout + res.stderr)[-2000:] + log.read_text()[-2000:]
    assert _state(tmp_path / "sweeps" / "s2", "m-seed0")["status"] == "done"
    assert (tmp_path / "sweeps" / "s2" / "trials" / "m-seed0" / "final_eval.json").is_file()


@pytest.mark.parametrize("how", ["--address", "RAY_ADDRESS"])
def test_a_sweep_on_an_unreachable_cluster_is_one_line_and_leaves_no_folder(
    tmp_path, capsys, monkeypatch, how
):
    f = tmp_path / "mini.yaml"
    f.write_text(f"out_dir: {tmp_path}\nseeds: [0]\ntrials:\n  - {{name: a, preset: oracle}}\n")
    args = ["sweep", str(f)]
    if how == "--address":
        args += ["--address", "127.0.0.1:9"]
    else:
        monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    t0 = time.monotonic()
    assert main(args) == 1
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Ray cluster answers there" in err[0], err
    assert not (tmp_path / "mini").exists()


@pytest.mark.slow
def test_a_trial_that_asks_for_a_gpu_share_gets_a_device(tmp_path):
    """With Ray's logical GPUs (num_gpus declared on a CPU machine) a trial asking for a share
    of one is given a device (CUDA_VISIBLE_DEVICES), recorded in its state."""
    import ray

    from rmtl.sweep.run import run_sweep

    f = tmp_path / "gpu.yaml"
    f.write_text(
        f"out_dir: {tmp_path}\nseeds: [0]\nset: {SMALL}\nresources: {{cpu: 1, gpu: 0.25}}\n"
        "trials:\n  - {name: g, preset: oracle, set: {run.total_steps: 64}}\n"
    )
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False)
    try:
        assert run_sweep(f) == 0
    finally:
        ray.shutdown()
    attempt = _state(tmp_path / "gpu", "g-seed0")["attempts"][0]
    assert attempt["gpus"] == "0"
