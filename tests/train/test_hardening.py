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
from rmtl.train.stage1 import run_training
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
    for f in SRC.rglob("*.py"):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            if pat.search(line):
                offenders.append(f"{f.relative_to(SRC)}:{i}: {line.strip()}")
    assert not offenders, offenders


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


def test_a_run_dir_is_owned_by_one_process(trained, tmp_path):
    run = copy_run(trained, tmp_path / "run")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from rmtl.run.lock import RunLock; "
            f"RunLock({str(run)!r}).acquire(); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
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
