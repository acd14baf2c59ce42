"""The sweep report: interval maths against hand values, the table from run directories, and the
resume bookkeeping (what is done, what resumes, what starts over)."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import yaml

from rmtl.errors import RmtlError
from rmtl.sweep import report
from rmtl.sweep.run import (
    _close_interrupted_attempts,
    _rows_since,
    prepare,
    read_state,
    trial_status,
    write_state,
)
from rmtl.sweep.spec import Trial


def test_t_quantiles():
    assert report.t975(1) == 12.706 and report.t975(2) == 4.303 and report.t975(30) == 2.042
    # between anchors the one at or below df (t(31) = 2.040 exactly: never narrower)
    assert report.t975(31) == 2.042 and report.t975(40) == 2.021 and report.t975(59) == 2.021
    assert report.t975(120) == 1.980 and report.t975(10**6) == 1.980
    with pytest.raises(ValueError):
        report.t975(0)


def test_seed_interval_by_hand():
    # [0.9, 0.8]: mean 0.85, s = 0.0707107, s/sqrt(2) = 0.05, t(1) = 12.706 -> +-0.6353, clipped
    m, lo, hi = report.seed_interval([0.9, 0.8])
    assert m == pytest.approx(0.85) and lo == pytest.approx(0.2147, abs=1e-4) and hi == 1.0
    # [0.5, 0.6, 0.7]: s = 0.1, s/sqrt(3) = 0.0577350, t(2) = 4.303 -> +-0.248434
    m, lo, hi = report.seed_interval([0.5, 0.6, 0.7])
    assert m == pytest.approx(0.6)
    assert lo == pytest.approx(0.351566, abs=1e-6) and hi == pytest.approx(0.848434, abs=1e-6)
    m, lo, hi = report.seed_interval([0.4])
    assert m == 0.4 and math.isnan(lo) and math.isnan(hi)
    assert report.seed_interval([0.7, 0.7]) == (pytest.approx(0.7), 0.7, 0.7)


def test_pooled_interval_by_hand():
    # 340 of 400: Wilson centre 0.846677, half-width 0.034985
    p, lo, hi = report.pooled_interval([180, 160], [200, 200])
    assert p == 0.85
    assert lo == pytest.approx(0.811692, abs=1e-5) and hi == pytest.approx(0.881662, abs=1e-5)
    assert all(math.isnan(x) for x in report.pooled_interval([], []))


def _fake_sweep(tmp_path, finals, stages=5, reached=(30000, None)):
    """A sweep directory as `rmtl sweep` leaves it, without training anything."""
    sweep = tmp_path / "sw"
    trials = []
    for seed, (succ, n) in enumerate(finals):
        t = Trial(
            name=f"oracle-seed{seed}",
            group="oracle",
            seed=seed,
            preset="oracle",
            overrides=[],
            resources={"cpu": 1},
        )
        trials.append(t.model_dump(mode="json"))
        run = t.run_dir(sweep)
        run.mkdir(parents=True)
        cfg = {"privileged": True, "curriculum": {"stages": [{}] * stages}}
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
        cur = [{"env_steps": 10000 * (i + 1), "stage": i} for i in range(1, stages - 1)]
        if reached[seed] is not None:
            cur.append({"env_steps": reached[seed], "stage": stages - 1})
        (run / "curriculum.jsonl").write_text("".join(json.dumps(c) + "\n" for c in cur))
        ev = [{"env_steps": s, "success_rate": s / 100000 + 0.1 * seed} for s in (20000, 40000)]
        (run / "eval.jsonl").write_text("".join(json.dumps(e) + "\n" for e in ev))
        (run / "final_eval.json").write_text(json.dumps({"success_rate": succ / n, "episodes": n}))
        (run / "metrics.jsonl").write_text(json.dumps({"env_steps": 40000}) + "\n")
        write_state(sweep, t.name, {"status": "done", "attempts": [{"train_s": 100, "eval_s": 5}]})
    (sweep / "trials.json").write_text(json.dumps(trials))
    (sweep / "sweep.yaml").write_text("trials: [{preset: oracle}]\n")
    (sweep / "sessions.jsonl").write_text('{"wall_s": 150}\n{"wall_s": 60}\n')
    return sweep


def test_table_from_run_directories(tmp_path):
    sweep = _fake_sweep(tmp_path, [(180, 200), (160, 200)])
    (row,) = report.summarise(report.collect(sweep))
    assert row["privileged"] and row["seeds_done"] == 2 and row["per_seed"] == [0.9, 0.8]
    assert row["success_mean"] == pytest.approx(0.85)
    assert row["success_ci_seeds"][0] == pytest.approx(0.2147, abs=1e-4)
    assert row["success_ci_episodes"][0] == pytest.approx(0.811692, abs=1e-5)
    assert row["steps_to_last_stage"] == 30000 and row["reached_last_stage"] == "1/2"
    assert row["wall_s_mean"] == 105 and row["wall_s_total"] == 210
    paths = report.write_report(sweep)
    text = paths["md"].read_text()
    assert "oracle (PRIVILEGED)" in text and "0.850" in text and "Sweep wall time 210 s" in text
    assert paths["png"].stat().st_size > 1000
    assert json.loads(paths["json"].read_text())["groups"][0]["episodes"] == 400


def test_wall_per_trial_counts_finished_trials_only(tmp_path):
    sweep = _fake_sweep(tmp_path, [(180, 200), (160, 200)])
    run = sweep / "trials" / "oracle-seed1"
    (run / "final_eval.json").unlink()  # seed 1 stopped part-way: 40 s of training so far
    write_state(sweep, "oracle-seed1", {"status": "interrupted", "attempts": [{"train_s": 40}]})
    (row,) = report.summarise(report.collect(sweep))
    assert row["seeds_done"] == 1 and row["wall_s_mean"] == 105 and row["wall_s_total"] == 145
    assert "| 105 s |" in report.markdown([row], None)
    (sweep / "trials" / "oracle-seed0" / "final_eval.json").unlink()  # none finished
    (row,) = report.summarise(report.collect(sweep))
    assert row["wall_s_mean"] is None and "| — |" in report.markdown([row], None)


def test_trials_that_end_parked_are_counted_and_named(tmp_path):
    sweep = _fake_sweep(tmp_path, [(180, 200), (0, 200)])
    rows = [
        {"env_steps": 2048 * i, "share_approach": 0.01, "share_align": 0.03}
        | {"share_grasp": 0.96, "rolling_success_100": 0.0}
        for i in range(1, 60)
    ]
    run = sweep / "trials" / "oracle-seed1"
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    recs = report.collect(sweep)
    assert recs[0]["parked"] is None and recs[1]["parked"]["micro_task"] == "grasp"
    (row,) = report.summarise(recs)
    assert row["parked"] == ["grasp"]
    text = report.markdown([row], None)
    assert "| 1/2 (grasp) |" in text and "Ends parked: the trials whose last 100,000" in text
    row["parked"] = ["grasp", "grasp"]
    assert "| 2/2 (grasp) |" in report.markdown([row], None)
    row["parked"] = []
    assert "| 0/2 |" in report.markdown([row], None)


def test_one_stage_curriculum_starts_in_the_last_stage(tmp_path):
    sweep = _fake_sweep(tmp_path, [(1, 2)], stages=1, reached=(None,))
    (row,) = report.summarise(report.collect(sweep))
    assert row["steps_to_last_stage"] == 0 and row["reached_last_stage"] == "1/1"


def test_a_run_that_starts_in_the_last_stage_reached_it_at_0(tmp_path):
    """Stage 2 over a finished worker starts in the last stage: no curriculum row says so."""
    sweep = _fake_sweep(tmp_path, [(180, 200), (160, 200)], reached=(None, None))
    for seed, stage in ((0, 4), (1, 3)):
        run = sweep / "trials" / f"oracle-seed{seed}"
        (run / "curriculum.jsonl").write_text("")
        row = {"env_steps": 640, "curriculum_stage": stage}
        (run / "metrics.jsonl").write_text(json.dumps(row) + "\n")
    recs = report.collect(sweep)
    assert [r["steps_to_last_stage"] for r in recs] == [0, None]


def test_a_trial_not_started_has_no_steps_to_the_last_stage(tmp_path):
    """Mid-sweep: a trial without a run directory yet is not counted as having reached the last
    stage (it has no config to read the stages from), and its preset still says PRIVILEGED."""
    sweep = _fake_sweep(tmp_path, [(180, 200), (160, 200)], reached=(30000, 50000))
    shutil.rmtree(sweep / "trials" / "oracle-seed1")
    (sweep / "state" / "oracle-seed1.json").unlink()
    (row,) = report.summarise(report.collect(sweep))
    assert row["steps_to_last_stage"] == 30000 and row["reached_last_stage"] == "1/2"
    assert row["seeds_done"] == 1 and row["privileged"]
    rec = report.collect(sweep)[1]
    assert rec["status"] == "new" and rec["privileged"] and rec["steps_to_last_stage"] is None


def test_status_done_partial_new(tmp_path):
    t = Trial(name="a-seed0", group="a", seed=0, preset="oracle", overrides=[], resources={})
    assert trial_status(tmp_path, t) == "new"
    (t.run_dir(tmp_path) / "checkpoints").mkdir(parents=True)
    assert trial_status(tmp_path, t) == "new"  # a folder with no checkpoint starts over
    (t.run_dir(tmp_path) / "checkpoints" / "step_000000160").mkdir()
    assert trial_status(tmp_path, t) == "partial"
    write_state(tmp_path, t.name, {"status": "running", "attempts": [{"started": 1.0}]})
    assert trial_status(tmp_path, t) == "partial"
    _close_interrupted_attempts(tmp_path, [t.name])
    st = read_state(tmp_path, t.name)
    assert st["status"] == "interrupted" and st["attempts"][0]["interrupted"]
    assert st["attempts"][0]["train_s"] > 0
    write_state(tmp_path, t.name, {"status": "done", "attempts": []})
    assert trial_status(tmp_path, t) == "done"


def test_prepare_refuses_to_overwrite_and_to_resume_a_changed_file(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(f"out_dir: {tmp_path}/out\ntrials: [{{preset: oracle}}]\nseeds: [0]\n")
    spec, sweep_dir, trials = prepare(f, resume=False)
    assert sweep_dir == tmp_path / "out" / "s" and [t.name for t in trials] == ["oracle-seed0"]
    assert (sweep_dir / "sweep.yaml").is_file() and (sweep_dir / "trials.json").is_file()
    with pytest.raises(RmtlError, match="--resume"):
        prepare(f, resume=False)
    prepare(f, resume=True)  # same file: fine
    prepare(sweep_dir, resume=True)  # the directory: fine
    with pytest.raises(RmtlError, match="add --resume"):
        prepare(sweep_dir, resume=False)
    _, elsewhere, _ = prepare(f, resume=False, out=tmp_path / "else")  # --out
    assert elsewhere == tmp_path / "else" / "s"
    f.write_text(f"out_dir: {tmp_path}/out\ntrials: [{{preset: oracle}}]\nseeds: [0, 1]\n")
    with pytest.raises(RmtlError, match="differs"):
        prepare(f, resume=True)
    with pytest.raises(RmtlError, match="no sweep to resume"):
        g = tmp_path / "t.yaml"
        g.write_text(f"out_dir: {tmp_path}/out\ntrials: [{{preset: oracle}}]\n")
        prepare(g, resume=True)


def test_rows_since_skips_a_row_being_written_and_restarts_after_a_rewrite(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text('{"a": 1}\n{"a": 2}\n{"a": ')
    rows, off = _rows_since(p, 0)
    assert rows == [{"a": 1}, {"a": 2}]
    with open(p, "a") as f:
        f.write("3}\n")
    rows, off = _rows_since(p, off)
    assert rows == [{"a": 3}]
    p.write_text('{"a": 1}\n')  # a resume trimmed the file
    rows, _ = _rows_since(p, off)
    assert rows == [{"a": 1}]
