"""``rmtl reproduce``: the plan on a dry run, the report from hand-made results, bad input."""

from __future__ import annotations

import json

import pytest

from rmtl.cli import main as cli_main
from rmtl.errors import ConfigError
from rmtl.sweep.reproduce import PAPER, make_plan, write_report
from rmtl.sweep.spec import expand, parse_sweep


def test_dry_run_plan_runs_what_the_paper_needs_in_order(tmp_path, capsys):
    out = tmp_path / "job"
    rc = cli_main(
        [
            "reproduce",
            "--reward",
            "surrogate",
            "--seeds",
            "2",
            "--steps",
            "300000",
            "--out",
            str(out),
            "--dry-run",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "PRIVILEGED rehearsal" in text and "nothing ran" in text
    plan = json.loads((out / "plan.json").read_text())
    assert [p["id"] for p in plan["phases"]] == [
        "stage1",
        "stage2",
        "compare-seed0",
        "compare-seed1",
        "reward-report",
        "figures",
        "report",
    ]
    needs = {p["id"]: p["needs"] for p in plan["phases"]}
    assert needs["stage2"] == ["stage1"] and needs["compare-seed1"] == ["stage1", "stage2"]
    assert set(needs["figures"]) == {
        "stage1",
        "stage2",
        "compare-seed0",
        "compare-seed1",
        "reward-report",
    }
    assert needs["report"] == ["figures"]
    # Stage 1: RMTL and every baseline/ablation x 2 seeds, the surrogate swapped in, a
    # checkpoint at 14/15 of the budget (the paper's 560k of 600k)
    s1 = parse_sweep(plan["sweeps"]["stage1"])
    trials = expand(s1)
    assert sorted(t.name for t in trials) == sorted(
        f"{g}-seed{k}"
        for g in (
            "rmtl",
            "single_prompt_6views",
            "single_prompt_wide_view",
            "no_curriculum",
            "plain_ppo",
        )
        for k in (0, 1)
    )
    assert "vlm.model=surrogate" in s1.set and "run.checkpoint_every=20000" in s1.set
    assert plan["worker_step"] == 280_000 and 280_000 % 20_000 == 0
    # Stage 2: one manager per seed over that seed's RMTL worker at that checkpoint
    t2 = expand(parse_sweep(plan["sweeps"]["stage2"]))
    assert [t.worker for t in t2] == [
        str(out / "stage1" / "trials" / f"rmtl-seed{k}@280000") for k in (0, 1)
    ]
    assert "run.total_steps=100000" in t2[0].overrides  # a third of Stage 1, as 200k of 600k
    rows = dict(next(p for p in plan["phases"] if p["id"] == "compare-seed1")["rows"])
    assert rows["rule (same worker)"].endswith("stage2/trials/manager-seed1@rule")
    assert rows["single prompt"].endswith("stage1/trials/single_prompt_6views-seed1")
    # a dry run's plan alone does not block the real start; other contents do
    assert cli_main(["reproduce", "--out", str(out), "--resume", "--dry-run"]) == 0


def test_the_oracle_rehearsal_has_no_single_prompt_rows(tmp_path):
    plan = make_plan("oracle", 1, 1500, 500, 10, tmp_path)
    groups = [t["name"] for t in plan["sweeps"]["stage1"]["trials"]]
    assert groups == ["rmtl", "no_curriculum", "plain_ppo"]
    rows = dict(plan["phases"][2]["rows"])
    assert "single prompt" not in rows and "reward.mode=oracle" in plan["sweeps"]["stage1"]["set"]


def test_bad_input_is_one_line(tmp_path, capsys):
    with pytest.raises(ConfigError, match="--reward"):
        make_plan("clip", 1, 1000, 10, 10, tmp_path)
    assert cli_main(["reproduce", "--out", str(tmp_path / "none"), "--resume"]) == 2
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("")
    assert cli_main(["reproduce", "--out", str(tmp_path / "busy"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no plan.json" in err[0] and "not empty" in err[1]


def test_report_puts_the_papers_numbers_beside_the_runs(tmp_path):
    plan = make_plan("surrogate", 2, 1500, 500, 10, tmp_path)
    vals = {
        "learned manager": (0.9, 0.8),
        "rule (same worker)": (0.7, 0.6),
        "single prompt": (0.0, 0.1),
    }
    for k in range(2):
        rows = [
            {
                "role": role,
                "success_rate": v[k],
                "ci95": [v[k] - 0.05, v[k] + 0.05],
                "agreement": 0.5 if role == "learned manager" else None,
            }
            for role, v in vals.items()
        ]
        (tmp_path / f"compare-seed{k}").mkdir()
        (tmp_path / f"compare-seed{k}" / "compare.json").write_text(json.dumps(rows))
    text = write_report(plan, tmp_path).read_text()
    assert "PRIVILEGED" in text.splitlines()[0]
    line = next(x for x in text.splitlines() if x.startswith("| learned manager"))
    assert f"| {100 * PAPER['manager']:.1f} | 85.0 |" in line and "(paper 73)" in line
    assert "90.0 [85.0, 95.0], 80.0 [75.0, 85.0]" in line
    assert next(x for x in text.splitlines() if x.startswith("| non-hierarchical")).count("not run")
    # the freeze is said, and why the surrogate's single prompt is not the paper's baseline
    assert "Stage 2 500 (the worker frozen for the first 125) over the worker" in text
    assert "global prompt responds as its grasp target does" in text
    oracle = make_plan("oracle", 2, 1500, 500, 10, tmp_path / "o")
    (tmp_path / "o").mkdir()
    assert "global prompt" not in write_report(oracle, tmp_path / "o").read_text()


def test_a_stage2_sweep_entry_needs_a_stage2_preset():
    spec = parse_sweep({"trials": [{"preset": "oracle", "worker": "runs/w-seed{seed}"}]})
    with pytest.raises(ConfigError, match="worker:. is for Stage-2 presets"):
        expand(spec)
    spec = parse_sweep({"trials": [{"preset": "stage2"}]})
    with pytest.raises(ConfigError, match="needs a worker"):
        expand(spec)
    spec = parse_sweep(
        {"seeds": [3], "trials": [{"preset": "stage2", "worker": "w-seed{seed}@5k"}]}
    )
    assert expand(spec)[0].worker == "w-seed3@5k"


def test_a_phase_stopped_and_resumed_counts_the_time_of_both_sessions(tmp_path, monkeypatch):
    from rmtl.sweep import reproduce as rp

    plan = make_plan("surrogate", 1, 1500, 500, 10, tmp_path)
    clock = iter(range(0, 10_000, 10))  # every perf_counter() call 10 s later
    monkeypatch.setattr(rp.time, "perf_counter", lambda: float(next(clock)))
    calls = []

    def fake_phase(plan, ph, out, address):
        calls.append(ph["id"])
        if calls == ["stage1"]:
            raise KeyboardInterrupt  # Ctrl-C in the first session's Stage 1
        return 0

    monkeypatch.setattr(rp, "run_phase", fake_phase)
    assert rp.reproduce(plan, tmp_path) == 130
    assert json.loads((tmp_path / "partial.json").read_text()) == {"stage1": 10.0}
    assert rp.reproduce(plan, tmp_path) == 0  # --resume
    done = json.loads((tmp_path / "done.json").read_text())
    assert done["stage1"]["wall_s"] == 20.0 and done["stage1"]["earlier_sessions_s"] == 10.0
    assert done["stage2"]["wall_s"] == 10.0 and done["stage2"]["earlier_sessions_s"] == 0.0
    assert json.loads((tmp_path / "partial.json").read_text()) == {}
    write_report(plan, tmp_path)
    text = (tmp_path / "report.md").read_text()
    assert "| stage1 | 20 | 10 |" in text
    assert f"| **all** | {sum(v['wall_s'] for v in done.values()):.0f} | |" in text


def test_the_oracle_rehearsal_has_no_reward_report_phase_and_old_plans_skip_it(tmp_path, capsys):
    """The reward report refuses a reward that is not a VLM: with the phase in the plan, an
    oracle rehearsal could never finish, and every --resume stopped there again."""
    from rmtl.sweep.reproduce import run_phase

    plan = make_plan("oracle", 1, 1500, 500, 10, tmp_path)
    kinds = [p["kind"] for p in plan["phases"]]
    assert "reward-report" not in kinds and kinds[-2:] == ["figures", "report"]
    assert "reward-report" not in plan["phases"][-2]["needs"]
    old = {"id": "reward-report", "kind": "reward-report", "preset": "oracle", "set": []}
    assert run_phase(plan, {**old, "episodes": 2}, tmp_path, None) == 0
    assert not (tmp_path / "reward-report").exists()


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--set", "ppo.lr=1"], "ppo.lr"),
        (["--stage2-set", "selector.nope=1"], "selector.nope"),
        (["--max-concurrent", "0"], "--max-concurrent"),
        (["--report-episodes", "0"], "--report-episodes"),
        (["--eval-episodes", "0"], "--eval-episodes"),
    ],
)
def test_a_refused_setting_is_one_line_before_anything_is_written(tmp_path, capsys, extra, needle):
    out = tmp_path / "job"
    args = ["reproduce", "--reward", "oracle", "--seeds", "1", "--steps", "1500", "--out", str(out)]
    for dry in ([], ["--dry-run"]):
        assert cli_main([*args, *extra, *dry]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert not out.exists()  # a fixed rerun is not refused as "exists, use --resume"


def test_damaged_plans_and_a_file_as_out_are_one_line(tmp_path, capsys):
    job = tmp_path / "job"
    job.mkdir()
    (job / "plan.json").write_text("{not json")
    assert cli_main(["reproduce", "--out", str(job), "--resume"]) == 2
    f = tmp_path / "file"
    f.write_text("x")
    assert cli_main(["reproduce", "--reward", "oracle", "--out", str(f), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "damaged" in err[0] and "a file is in the way" in err[1], err


def test_resume_says_when_it_ignores_a_changed_reward_or_seeds(tmp_path, capsys):
    out = tmp_path / "job"
    base = ["reproduce", "--reward", "oracle", "--seeds", "1", "--steps", "1500", "--out", str(out)]
    assert cli_main([*base, "--dry-run"]) == 0
    capsys.readouterr()
    import rmtl.sweep.reproduce as rp

    ran = []
    orig = rp.reproduce
    rp.reproduce = lambda plan, out, address=None: ran.append(plan) or 0
    try:
        rc = cli_main(
            ["reproduce", "--reward", "surrogate", "--seeds", "2", "--out", str(out), "--resume"]
        )
    finally:
        rp.reproduce = orig
    assert rc == 0 and ran[0]["reward"] == "oracle"
    err = capsys.readouterr().err
    assert "ignored" in err and "--reward surrogate" in err and "--seeds 2" in err


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # starts a local Ray instance
def test_sigterm_to_the_whole_job_stops_reproduce_with_its_runs_saved(tmp_path):
    """`timeout`/Slurm signal every process of the job: reproduce stops its Stage-1 sweep as
    Ctrl-C does, every running trial writes a checkpoint, and it says how to continue."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("ray.tune")
    out = tmp_path / "job"
    cmd = [sys.executable, "-m", "rmtl.cli", "reproduce", "--reward", "oracle", "--seeds", "1"]
    cmd += ["--steps", "100000", "--max-concurrent", "1", "--out", str(out)]
    for o in ("env.n_envs=4", "ppo.batch_size=32", "run.checkpoint_every=320", "run.threads=1"):
        cmd += ["--set", o]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True
    )
    deadline = time.time() + 400

    def running_checkpoints():
        return sorted((out / "stage1" / "trials").glob("*/checkpoints/step_*"))

    while time.time() < deadline and proc.poll() is None and not running_checkpoints():
        time.sleep(0.5)
    assert proc.poll() is None, proc.stdout.read().decode()[-3000:]
    os.killpg(proc.pid, signal.SIGTERM)
    text = proc.communicate(timeout=300)[0].decode()
    assert proc.returncode == 130, text[-3000:]
    assert f"continue with: rmtl reproduce --out {out} --resume" in text, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    assert "stage1" in json.loads((out / "partial.json").read_text())
    states = [json.loads(p.read_text()) for p in (out / "stage1" / "state").glob("*.json")]
    assert sorted(s["status"] for s in states)[0] == "interrupted"  # the rest never started
    assert {s["status"] for s in states} <= {"interrupted", "new"}


def test_the_vlm_plan_asks_for_gpus_and_the_shared_scorer_and_rehearsals_do_not(tmp_path):
    """Ray hides GPUs from a trial that asks for none: the real run asks for a share of one and
    scores through one shared copy of the VLM per GPU (as paper_grid does)."""
    vlm = make_plan("vlm", 1, 1500, 500, 10, tmp_path)
    for name in ("stage1", "stage2"):
        sw = vlm["sweeps"][name]
        assert sw["resources"] == {"cpu": 1, "gpu": 0.25}
        assert "vlm.backend=ray" in sw["set"]
        for t in expand(parse_sweep(sw)):  # a trial's own --set still comes last
            assert t.overrides.index("vlm.backend=ray") < len(t.overrides)
    cpu = make_plan("vlm", 1, 1500, 500, 10, tmp_path, gpu_per_run=0)
    assert cpu["sweeps"]["stage1"]["resources"] == {"cpu": 1}
    assert "vlm.backend=ray" not in cpu["sweeps"]["stage1"]["set"]
    for reward in ("surrogate", "oracle"):
        sw = make_plan(reward, 1, 1500, 500, 10, tmp_path)["sweeps"]["stage1"]
        assert sw["resources"] == {"cpu": 1} and "vlm.backend=ray" not in sw["set"]
    with pytest.raises(ConfigError, match="--gpu-per-run"):
        make_plan("vlm", 1, 1500, 500, 10, tmp_path, gpu_per_run=2)


def test_a_vlm_job_with_no_gpu_to_schedule_on_is_one_line_before_anything_is_written(
    tmp_path, capsys, monkeypatch
):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "job"
    assert cli_main(["reproduce", "--reward", "vlm", "--seeds", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no GPU here" in err[0] and "--gpu-per-run 0" in err[0]
    assert not out.exists()
    # the dry run still prints and writes the plan (it may be planned on a laptop)
    dry = ["reproduce", "--reward", "vlm", "--seeds", "1", "--out", str(out), "--dry-run"]
    assert cli_main(dry) == 0
    assert (out / "plan.json").is_file()


@pytest.mark.parametrize("how", ["--address", "RAY_ADDRESS"])
def test_an_unreachable_cluster_is_one_line_within_seconds_and_leaves_nothing(
    tmp_path, capsys, monkeypatch, how
):
    import time

    pytest.importorskip("ray")
    dead = "127.0.0.1:9"  # the discard port: nothing listens there
    args = ["reproduce", "--reward", "oracle", "--seeds", "1", "--out", str(tmp_path / "job")]
    if how == "--address":
        args += ["--address", dead]
    else:
        monkeypatch.setenv("RAY_ADDRESS", dead)
    t0 = time.monotonic()
    assert cli_main(args) == 1
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{how} {dead}: no Ray cluster answers there" in err[0], err
    assert not (tmp_path / "job").exists()
