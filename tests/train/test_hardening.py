"""Run directories that cannot be corrupted, checkpoints that cannot run code, configs that
cannot poison training."""

from __future__ import annotations

import json
import pickle
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rmtl.cli import main as cli_main
from rmtl.errors import RmtlError
from rmtl.run import checkpoint as ck
from rmtl.run.lock import RunLock
from rmtl.train.run import run_training
from tests.train.test_train import rows, tiny

SRC = Path(__file__).resolve().parents[2] / "src" / "rmtl"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny oracle run with checkpoints at 80 and 160 env steps."""
    tmp = tmp_path_factory.mktemp("hard")
    cfg = tiny("oracle", tmp, "eval.every_steps=0", "run.keep_checkpoints=5")
    run_training(cfg, argv=["test"])
    return tmp / "run"


def copy_run(run: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(run, dst)
    (dst / ".lock").unlink(missing_ok=True)
    return dst


def test_checkpoints_have_manifests_and_no_pickles(trained):
    cks = ck.list_checkpoints(trained)
    assert [c.name for c in cks] == ["step_000000080", "step_000000160"]
    for c in cks:
        assert ck.verify_checkpoint(c) is None
        names = {p.name for p in c.iterdir()}
        assert "manifest.json" in names and not any(n.endswith((".pkl", ".zip")) for n in names)
    assert not list((trained / "checkpoints").glob(".tmp-*"))


def test_no_unpickling_load_path_in_the_package():
    offenders = []
    pat = re.compile(
        r"pickle\.load|cloudpickle|PPO\.load|allow_pickle=True|weights_only=False|VecNormalize\.load"
    )
    # The env workers unpickle the env factory their own learner sends down their private pipe
    # (as SB3's SubprocVecEnv does): no file is read. That module only.
    pipe_only = {Path("envs/worker.py")}
    for f in SRC.rglob("*.py"):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            if pat.search(line) and f.relative_to(SRC) not in pipe_only:
                offenders.append(f"{f.relative_to(SRC)}:{i}: {line.strip()}")
    assert not offenders, offenders
    worker = (SRC / "envs" / "worker.py").read_text()
    assert "open(" not in worker and "read_bytes" not in worker and ".load(" not in worker


class _Boom:
    def __reduce__(self):
        return (Path.touch, (Path(_Boom.marker),))


def test_a_malicious_pickle_in_a_run_dir_is_never_executed(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    marker = tmp_path / "pwned"
    _Boom.marker = str(marker)
    latest = ck.list_checkpoints(run)[-1]
    for name in ("rng.pkl", "episodes.pkl", "vecnormalize.pkl", "model.pkl"):
        (latest / name).write_bytes(pickle.dumps(_Boom()))
    # ignored: eval and resume read only the data files the manifest lists
    assert cli_main(["eval", str(run), "--episodes", "2", "--n-envs", "2"]) == 0
    assert not marker.exists()
    # a policy.pt replaced by a code-running pickle (manifest updated to match) is refused
    (latest / "policy.pt").write_bytes(pickle.dumps(_Boom()))
    man = json.loads((latest / "manifest.json").read_text())
    man["files"]["policy.pt"] = {
        "size": (latest / "policy.pt").stat().st_size,
        "sha256": ck._sha256(latest / "policy.pt"),
    }
    (latest / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(RmtlError, match="more than tensors"):
        ck.load_checkpoint_for_eval(latest)
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["truncate_policy", "corrupt_state", "drop_manifest"])
def test_damaged_latest_checkpoint_falls_back_with_one_line(trained, tmp_path, damage, capsys):
    run = copy_run(trained, tmp_path / "run")
    latest = ck.list_checkpoints(run)[-1]
    if damage == "truncate_policy":
        p = latest / "policy.pt"
        p.write_bytes(p.read_bytes()[:100])
    elif damage == "corrupt_state":
        (latest / "state.json").write_text('{"env_steps": 16')
    else:
        (latest / "manifest.json").unlink()
    msgs = []
    assert ck.latest_checkpoint(run, warn=msgs.append).name == "step_000000080"
    assert len(msgs) == 1 and "step_000000160" in msgs[0] and "using step_000000080" in msgs[0]
    assert cli_main(["eval", str(run), "--episodes", "2", "--n-envs", "2"]) == 0
    err = capsys.readouterr().err
    assert "damaged; using step_000000080" in err
    with pytest.raises(RmtlError, match="checkpoint"):
        ck.resolve_checkpoint(latest)  # named explicitly: refused, not silently replaced


def test_resume_falls_back_to_the_newest_intact_checkpoint(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    latest = ck.list_checkpoints(run)[-1]
    (latest / "policy.pt").write_bytes(b"")
    # and a torn last line in the metrics log (OOM kill, full disk)
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"env_steps": 999, "time_')
    summary = run_training(resume_dir=run)
    assert summary["env_steps"] == 160
    assert "using step_000000080" in capsys.readouterr().err
    assert [r["env_steps"] for r in rows(run / "metrics.jsonl")] == [80, 160]


def test_a_kill_while_replacing_a_checkpoint_leaves_one_to_resume(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    root = run / "checkpoints"
    step = ck.list_checkpoints(run)[-1]
    # killed after moving the old step aside, before the new one was renamed into place
    step.rename(root / f".old-{step.name}")
    (root / f".tmp-{step.name}").mkdir()
    (root / f".tmp-{step.name}" / "policy.pt").write_bytes(b"partial")
    ck.recover(run)
    assert ck.latest_checkpoint(run).name == step.name
    assert not list(root.glob(".tmp-*")) and not list(root.glob(".old-*"))
    # killed after the new one landed but before the old one was removed
    import shutil

    shutil.copytree(step, root / f".old-{step.name}")
    ck.recover(run)
    assert not list(root.glob(".old-*")) and ck.verify_checkpoint(step) is None


def test_old_format_run_is_refused_in_one_line(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    for c in ck.list_checkpoints(run):
        (c / "manifest.json").unlink()
        (c / "model.zip").write_bytes(b"PK")
    assert cli_main(["eval", str(run), "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rmtl 0.1" in err[0]


def hold_lock(path: Path) -> subprocess.Popen:
    """Another process holding ``RunLock(path)`` (kill it when done)."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time; from rmtl.run.lock import RunLock; "
            f"RunLock({str(path)!r}).acquire(); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_run_dir_is_owned_by_one_process(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    holder = hold_lock(run)
    try:
        res = subprocess.run(
            [sys.executable, "-m", "rmtl.cli", "train", "--resume", str(run)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = [x for x in res.stderr.splitlines() if x.strip()]
        assert res.returncode == 2 and len(lines) == 1
        assert f"pid {holder.pid}" in lines[0] and "in use" in lines[0]
    finally:
        holder.kill()
        holder.wait()
    # released on any exit (here: SIGKILL): the directory can be taken again
    with RunLock(run):
        pass


@pytest.mark.parametrize(
    "override, key",
    [
        ("ppo.learning_rate=inf", "ppo.learning_rate"),
        ("reward.success_bonus=.nan", "reward.success_bonus"),
        ("shaping.init_lo=.nan", "shaping.init_lo"),
        ("shaping.trend_weight=inf", "shaping.trend_weight"),
        ("ppo.clip_range=inf", "ppo.clip_range"),
        ("render.resolution=0", "render.resolution"),
        ("render.resolution=100000", "render.resolution"),
        ("render.resolution=-5", "render.resolution"),
        ('scorer.prompts=["", "b", "c"]', "scorer.prompts[0]"),
        ('scorer.single_prompt="a robot gripper and a red cube on a table"', "single_prompt"),
        ("run.name=../escape", "run.name"),
        ("run.name=a/b", "run.name"),
        ("run.out_dir={file}", "run.out_dir"),
        ("curriculum.stages=[]", "curriculum.stages"),
        (
            "curriculum.stages=[{difficulty: 1.0, d_range: [0.75, 1.0], threshold: 0.5},"
            " {difficulty: 0.0, d_range: [0.9, 1.0]}]",
            "curriculum.stages[1].difficulty",
        ),
        (
            "curriculum.stages=[{difficulty: 0.0, d_range: [0.0, 0.5], threshold: 0.5},"
            " {difficulty: 1.0, d_range: [0.4, 1.0]}]",
            "curriculum.stages[1].d_range",
        ),
    ],
)
def test_bad_config_values_are_one_line_errors(override, key, tmp_path, capsys):
    out = tmp_path / "runs"
    out.mkdir()
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    sets = [
        f"run.out_dir={out}",
        override.replace("{file}", str(a_file)),
    ]  # the probe wins (it is last)
    rc = cli_main(["train", "oracle", *sum((["--set", x] for x in sets), [])])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and key in err[0], err
    assert not any(out.iterdir())  # nothing half-written


def test_other_probes_are_one_line_errors(trained, tmp_path, capsys):
    cases = [
        (["train", str(tmp_path)], "is a folder"),
        (["eval", str(trained), "--json", str(tmp_path / "nope" / "x.json")], "does not exist"),
        (["eval", str(trained), "--n-envs", "0"], "--n-envs"),
        (["render", "--resolution", "0", "--out", str(tmp_path / "v.png")], "--resolution"),
    ]
    for argv, msg in cases:
        assert cli_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], (argv, err)


def test_hf_hub_name_is_not_doubled_in_the_offline_hint():
    from rmtl.vlm.embedder import _how_to_fix

    assert "download timm/PE-Core-bigG-14-448)" in _how_to_fix("hf-hub:timm/PE-Core-bigG-14-448")
    assert "download timm/PE-Core-T-16-384)" in _how_to_fix("PE-Core-T-16-384")


def test_read_jsonl_drops_blank_torn_and_non_object_lines(tmp_path):
    from rmtl.run.logs import read_jsonl

    p = tmp_path / "m.jsonl"
    p.write_text('{"env_steps": 1}\n\n[1, 2]\n{"env_steps": 2}\n{"env_st')
    assert read_jsonl(p) == [{"env_steps": 1}, {"env_steps": 2}]
    assert read_jsonl(tmp_path / "missing.jsonl") == []


# -- second pass: the filesystem's failures, dead-end run dirs, locks, races ----------------------
def _one_line(capsys) -> str:
    err = [x for x in capsys.readouterr().err.strip().splitlines() if x.strip()]
    assert len(err) == 1, err
    return err[0]


def test_extends_takes_a_shipped_preset_name_and_a_missing_base_is_one_line(tmp_path, capsys):
    f = tmp_path / "mine.yaml"
    f.write_text("extends: oracle\nrun:\n  total_steps: 1234\n")
    from rmtl.config.load import load_config

    cfg = load_config(f)
    assert cfg.reward.mode == "oracle" and cfg.run.total_steps == 1234
    g = tmp_path / "nested.yaml"
    g.write_text("extends: pick_place/oracle\n")
    assert load_config(g).task == "fetch_pick_place"
    h = tmp_path / "missing.yaml"
    h.write_text("extends: no_such_base.yaml\n")
    assert cli_main(["config", str(h)]) == 2
    assert "no_such_base.yaml" in _one_line(capsys)


@pytest.mark.parametrize("command", ["config", "train", "reward-report"])
def test_unrealisable_surrogate_cosines_are_rejected_when_the_config_loads(
    command, tmp_path, capsys
):
    out = tmp_path / "out"
    argv = [command, "surrogate", "--set", "vlm.surrogate.prompt_prompt_cos=0.1"]
    argv += ["--set", f"run.out_dir={tmp_path}"]
    if command == "reward-report":
        argv += ["--out", str(out)]
    assert cli_main(argv) == 2
    assert "not realisable" in _one_line(capsys)
    assert not out.exists() and not (tmp_path / "surrogate").exists()


def test_every_preset_needs_a_view(tmp_path, capsys):
    for preset in ("oracle", "dense", "surrogate"):
        assert cli_main(["config", preset, "--set", "render.views=[]"]) == 2
        assert "render.views" in _one_line(capsys)


def test_the_wide_view_variant_exists_only_when_the_wide_view_is_rendered():
    from rmtl.config.load import load_config
    from rmtl.eval.report import variants_for

    names = [v.name for v in variants_for(load_config("surrogate"))]
    assert "wide_view" in names
    cfg = load_config("surrogate", ["render.views=[close_up]"])
    assert "wide_view" not in [v.name for v in variants_for(cfg)]


def test_a_gl_context_that_fails_to_build_is_silent_when_collected():
    """MUJOCO_GL=osmesa without libOSMesa: the one-line error, not a second traceback from
    the half-built context's ``__del__``."""
    import gc

    from rmtl.envs.cameras import _gl_context

    class Ctx:
        def __init__(self, w, h):
            raise RuntimeError("no GL here")

        def __del__(self):
            raise AttributeError("'Ctx' object has no attribute '_context'")

    seen = []
    old, sys.unraisablehook = sys.unraisablehook, seen.append
    try:
        with pytest.raises(RuntimeError, match="no GL"):
            _gl_context(Ctx, 8, 8)
        gc.collect()
    finally:
        sys.unraisablehook = old
    assert not seen
    # and the scan can fail: a plain construction does leave the traceback
    seen = []
    sys.unraisablehook = seen.append
    try:
        with pytest.raises(RuntimeError):
            Ctx(8, 8)
        gc.collect()
    finally:
        sys.unraisablehook = old
    assert seen


@pytest.mark.parametrize("how", ["oserror", "torch_runtime_error"])
def test_a_full_disk_during_a_checkpoint_is_one_line_and_keeps_the_previous(
    how, trained, tmp_path, monkeypatch
):
    import errno

    import torch

    run = copy_run(trained, tmp_path / "run")
    before = ck.list_checkpoints(run)
    real_save = torch.save

    def full(obj, f, *a, **k):
        f.write(b"partial")
        if how == "oserror":
            raise OSError(errno.ENOSPC, "No space left on device", str(f.name))
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos")

    monkeypatch.setattr(ck.torch, "save", full)
    monkeypatch.setattr("rmtl.run.fs.disk_is_full", lambda path, below=1 << 20: True)
    _, model, _, _ = ck.load_checkpoint_for_eval(run)
    with pytest.raises(RmtlError) as exc:
        ck.save_checkpoint(run, 240, model, None, {"env_steps": 240}, keep=5)
    msg = str(exc.value)
    assert "\n" not in msg and "step_000000240" in msg and "step_000000160 is intact" in msg
    assert "--resume" in msg
    assert ck.list_checkpoints(run) == before and ck.latest_checkpoint(run) == before[-1]
    assert not list((run / "checkpoints").glob(".tmp-*"))
    # an error that is not the filesystem's is a bug: it is not dressed up
    monkeypatch.setattr("rmtl.run.fs.disk_is_full", lambda path, below=1 << 20: False)
    if how == "torch_runtime_error":
        with pytest.raises(RuntimeError):
            ck.save_checkpoint(run, 240, model, None, {"env_steps": 240}, keep=5)
    monkeypatch.setattr(ck.torch, "save", real_save)


def test_filesystem_errors_anywhere_are_one_line_naming_the_path(tmp_path, monkeypatch, capsys):
    import errno

    def refuse(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path / "runs" / "x.yaml"))

    monkeypatch.setattr("rmtl.train.run.write_run_files", refuse)
    rc = cli_main(["train", "oracle", "--set", f"run.out_dir={tmp_path / 'runs'}"])
    line = _one_line(capsys)
    assert rc == 1 and "x.yaml" in line and "read-only" in line.lower()


def test_a_read_only_out_dir_or_run_dir_is_one_line_and_creates_nothing(
    trained, tmp_path, monkeypatch, capsys
):
    import os

    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(
        "rmtl.run.fs.os.access", lambda p, m: False if Path(p) == ro else real(p, m)
    )
    assert cli_main(["train", "oracle", "--set", f"run.out_dir={ro / 'a' / 'b'}"]) == 1
    assert str(ro) in _one_line(capsys) and not any(ro.iterdir())
    run = copy_run(trained, tmp_path / "run")
    monkeypatch.setattr(
        "rmtl.train.run.os.access", lambda p, m: False if Path(p) == run else real(p, m)
    )
    assert cli_main(["train", "--resume", str(run)]) == 1
    line = _one_line(capsys)
    assert "read-only" in line and "cp -r" in line


def test_a_failed_start_removes_the_out_dir_it_made(tmp_path, monkeypatch, capsys):
    def boom(self):
        raise RmtlError("no GL here")

    monkeypatch.setattr("rmtl.train.stage1.Stage1Trainer.setup", boom)
    out = tmp_path / "new" / "runs"
    assert cli_main(["train", "oracle", "--set", f"run.out_dir={out}"]) == 2
    assert "no GL here" in _one_line(capsys)
    assert not (tmp_path / "new").exists()


def test_a_lock_that_is_a_folder_is_one_line(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    (run / ".lock").mkdir()
    assert cli_main(["train", "--resume", str(run)]) == 2
    assert "rmdir" in _one_line(capsys)


def test_a_run_killed_before_its_first_checkpoint_resumes_from_scratch(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    import shutil

    shutil.rmtree(run / "checkpoints")
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"env_steps": 999, "torn')
    summary = run_training(resume_dir=run)
    assert "from scratch" in capsys.readouterr().err
    assert summary["env_steps"] == 160
    keys = ["env_steps", "reward_mean", "success_rate", "curriculum_stage"]
    got = [[r.get(k) for k in keys] for r in rows(run / "metrics.jsonl")]
    want = [[r.get(k) for k in keys] for r in rows(trained / "metrics.jsonl")]
    assert got == want  # the same run as one never interrupted


def test_a_stage2_run_killed_during_bc_resumes_from_scratch(tmp_path, capsys):
    from rmtl.train.stage2 import stage2_config
    from tests.train.test_stage2 import S2

    worker = tmp_path / "w"
    run_training(tiny("oracle", worker, "eval.every_steps=0"), argv=["test"])
    cfg, _ = stage2_config(
        "stage2",
        worker / "run",
        [*S2, f"run.out_dir={tmp_path}", "run.name=s2", "run.total_steps=80"],
    )
    s2 = tmp_path / "s2"
    s2.mkdir()
    from rmtl.train.run import write_run_files

    write_run_files(cfg, s2, ["test"])  # what a run killed during its BC warm start leaves
    (s2 / "stage2_bc.json").write_text("{}")
    assert cli_main(["train", "--resume", str(s2)]) == 0
    assert "from scratch" in capsys.readouterr().err
    assert ck.latest_checkpoint(s2) is not None
    assert json.loads((s2 / "stage2_bc.json").read_text())["decision_states"] >= 8


def test_a_sweep_directory_has_one_driver(tmp_path):
    from rmtl.sweep.run import prepare, run_sweep

    f = tmp_path / "s.yaml"
    f.write_text(f"out_dir: {tmp_path}/out\ntrials: [{{preset: oracle}}]\nseeds: [0]\n")
    _, sweep_dir, _ = prepare(f, resume=False)
    holder = hold_lock(sweep_dir)
    try:
        with pytest.raises(RmtlError, match=f"pid {holder.pid}"):
            run_sweep(sweep_dir, resume=True)
    finally:
        holder.kill()
        holder.wait()


def test_a_checkpoint_being_read_survives_rotation(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    cks = ck.list_checkpoints(run)
    _, model, _, _ = ck.load_checkpoint_for_eval(run)  # holds 160 until released
    ck.release_reads()
    try:
        assert ck.hold_for_reading(cks[0])
        ck.save_checkpoint(run, 240, model, None, {"env_steps": 240}, keep=1)
        names = [c.name for c in ck.list_checkpoints(run)]
        assert names == ["step_000000080", "step_000000240"]  # 160 went; the read one stayed
    finally:
        ck.release_reads()
    ck.save_checkpoint(run, 320, model, None, {"env_steps": 320}, keep=1)
    assert [c.name for c in ck.list_checkpoints(run)] == ["step_000000320"]


def test_stage2_holds_its_worker_checkpoint_against_rotation(trained, tmp_path, monkeypatch):
    import shutil

    from rmtl.train.stage2 import stage2_config

    run = copy_run(trained, tmp_path / "run")
    ck.release_reads()
    try:
        _, got = stage2_config("stage2", run, [])  # the newest, 160, held until released
        assert got.name == "step_000000160"
        _, model, _, _ = ck.load_checkpoint_for_eval(run)
        ck.save_checkpoint(run, 240, model, None, {"env_steps": 240}, keep=1)
        assert "step_000000160" in [c.name for c in ck.list_checkpoints(run)]
    finally:
        ck.release_reads()

    # the newest vanishes between listing and locking: a run directory falls back ...
    run2 = copy_run(trained, tmp_path / "run2")
    real = ck.hold_for_reading
    gone = []

    def vanishing(c):
        if not gone:
            gone.append(c.name)
            shutil.rmtree(c)
        return real(c)

    monkeypatch.setattr(ck, "hold_for_reading", vanishing)
    try:
        _, got = stage2_config("stage2", run2, [])
        assert gone == ["step_000000160"] and got.name == "step_000000080"
        # ... a named checkpoint is one line
        gone.clear()
        run3 = copy_run(trained, tmp_path / "run3")
        with pytest.raises(RmtlError, match="removed while being read"):
            stage2_config("stage2", f"{run3}@80", [])
    finally:
        ck.release_reads()


def test_eval_retries_when_the_checkpoint_vanishes_and_never_calls_it_a_refusal(
    trained, tmp_path, monkeypatch
):
    import shutil

    run = copy_run(trained, tmp_path / "run")
    real = ck.restore_model
    calls = []

    def vanishing(model, ckpt, **kw):
        calls.append(ckpt.name)
        if len(calls) == 1:  # rotated away while being read
            ck.release_reads()
            shutil.rmtree(ckpt)
        return real(model, ckpt, **kw)

    monkeypatch.setattr(ck, "restore_model", vanishing)
    try:
        _, _, _, got = ck.load_checkpoint_for_eval(run)
    finally:
        ck.release_reads()
    assert calls == ["step_000000160", "step_000000080"] and got.name == "step_000000080"
    # a vanished policy file is a FileNotFoundError, not "holds more than tensors"
    with pytest.raises(FileNotFoundError):
        ck.read_policy(tmp_path / "nowhere")


def test_learnability_bench_measures_the_voc_with_the_cells_overrides(tmp_path):
    log = tmp_path / "calls.txt"
    fake = tmp_path / "rmtl"
    fake.write_text(
        "#!/usr/bin/env python3\n"
        "import json, pathlib, sys\n"
        f"open({str(log)!r}, 'a').write(' '.join(sys.argv[1:]) + '\\n')\n"
        "a = sys.argv[1:]\n"
        "for flag in ('--out', '--json'):\n"
        "    if flag in a:\n"
        "        p = pathlib.Path(a[a.index(flag) + 1])\n"
        "        (p if flag == '--out' else p.parent).mkdir(parents=True, exist_ok=True)\n"
        "        (p / 'report.json' if flag == '--out' else p).write_text('{}')\n"
    )
    fake.chmod(0o755)
    root = Path(__file__).resolve().parents[2]
    env = {
        **__import__("os").environ,
        "RMTL": str(fake),
        "PYTHON": "true",
        "OUT": str(tmp_path / "lb"),
        "CELLS": "hard:banded",
        "SET": "vlm.surrogate.signal=0.005",
    }
    subprocess.run(["bash", "bench/learnability.sh"], cwd=root, env=env, check=True)
    calls = log.read_text().splitlines()
    rr = [c for c in calls if c.startswith("reward-report")]
    assert len(rr) == 1 and "--set vlm.surrogate.signal=0.005" in rr[0]
    assert any(c.startswith("train") and "vlm.surrogate.signal=0.005" in c for c in calls)
    # the same SET again: the report is reused; another SET: measured again
    subprocess.run(["bash", "bench/learnability.sh"], cwd=root, env=env, check=True)
    assert sum(c.startswith("reward-report") for c in log.read_text().splitlines()) == 1
    env["SET"] = "vlm.surrogate.signal=0.01"
    subprocess.run(["bash", "bench/learnability.sh"], cwd=root, env=env, check=True)
    assert sum(c.startswith("reward-report") for c in log.read_text().splitlines()) == 2


@pytest.mark.parametrize(
    "suffix, needle",
    [
        ("@inf", "finite number"),
        ("@1e400", "finite number"),
        ("@-5", ">= 0"),
        ("@rule@80", "@rule / @manager comes last"),
        ("@manager@80", "@rule / @manager comes last"),
    ],
)
def test_bad_step_targets_are_one_line(trained, suffix, needle):
    """As compare takes them (parse_target) and as --worker and eval take them (at_step)."""
    from rmtl.eval.compare import parse_target

    with pytest.raises(RmtlError, match=re.escape(needle) + "|after @ comes rule"):
        parse_target(f"{trained}{suffix}")
    if "@rule" not in suffix and "@manager" not in suffix:
        with pytest.raises(RmtlError, match=re.escape(needle)):
            ck.at_step(f"{trained}{suffix}")


def test_eval_takes_run_at_step_and_refuses_a_negative_video(trained, tmp_path, capsys):
    out = tmp_path / "e.json"
    args = ["eval", f"{trained}@80", "--episodes", "2", "--n-envs", "1", "--json", str(out)]
    assert cli_main(args) == 0
    assert json.loads(out.read_text())["checkpoint"].endswith("step_000000080")
    assert cli_main(["eval", str(trained), "--episodes", "2", "--video", "-1"]) == 2
    assert "--video must be >= 0" in capsys.readouterr().err


def test_resume_skips_damaged_metrics_lines(trained, tmp_path):
    """Metrics are logs: a line of invalid UTF-8 or a non-number env_steps must not block a
    resume (a UnicodeDecodeError / TypeError traceback before the fix)."""
    run = copy_run(trained, tmp_path / "run")
    with open(run / "metrics.jsonl", "ab") as f:
        f.write(b'{"env_steps": 1\xff\xfe}\n')
        f.write(b'{"env_steps": "x", "loss": 1}\n')
    from tests.train.test_train import _resume

    r = _resume(run, 240)
    assert "2 damaged line(s) skipped" in r.stderr
    every = rows(run / "metrics.jsonl")
    steps = [row["env_steps"] for row in every]
    assert steps == sorted(steps) and steps[-1] >= 240
    # the first row after the resume comes before its first update: it carries the update
    # figures of the one before the checkpoint (nulls before the fix)
    first = next(row for row in every if row["env_steps"] > 160)
    for k in ("approx_kl", "entropy_loss", "value_loss", "learning_rate"):
        assert first[k] is not None, k


def test_a_negative_step_count_in_a_checkpoint_is_refused(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    latest = ck.list_checkpoints(run)[-1]
    p = latest / "ppo.json"
    c = json.loads(p.read_text())
    c["num_timesteps"] = -5
    p.write_text(json.dumps(c))
    man = json.loads((latest / "manifest.json").read_text())  # edited to match, as a user could
    man["files"]["ppo.json"] = {"size": p.stat().st_size, "sha256": ck._sha256(p)}
    (latest / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(RmtlError, match="num_timesteps is -5, not a count"):
        ck.load_checkpoint_for_eval(latest)


def test_a_background_scorer_failure_is_one_line_with_the_traceback_in_the_run(
    tmp_path, monkeypatch, capsys
):
    from rmtl.vlm.surrogate import SurrogateVLM

    calls = {"n": 0}
    real = SurrogateVLM.embed_states

    def flaky(self, batch, views):
        calls["n"] += 1
        if calls["n"] > 50:
            raise FloatingPointError("the model broke on step 51")
        return real(self, batch, views)

    monkeypatch.setattr(SurrogateVLM, "embed_states", flaky)
    over = ["eval.every_steps=0", "vlm.overlap=true", "run.checkpoint_every=40"]
    argv = ["train", "surrogate", *sum((["--set", o] for o in cfg_overrides(tmp_path, over)), [])]
    assert cli_main(argv) == 1
    err = [x for x in capsys.readouterr().err.strip().splitlines() if "error" in x]
    assert len(err) == 1 and "background VLM scorer failed (FloatingPointError" in err[0], err
    assert "--resume" in err[0] and "Traceback" not in err[0]
    log = (tmp_path / "run" / "errors.log").read_text()
    assert "Traceback" in log and "the model broke on step 51" in log


def cfg_overrides(tmp_path, extra):
    from tests.train.test_train import TINY

    return [*TINY, f"run.out_dir={tmp_path}", "run.name=run", *extra]
