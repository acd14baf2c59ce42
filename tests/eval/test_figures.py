"""``rmtl figures``: each figure's data file against the logs it was drawn from."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from rmtl.cli import main as cli_main
from rmtl.errors import RmtlError
from rmtl.eval.figures import _aligned, level_spans, make_figures, run_record


def _run(root: Path, name: str, seed: int, evals, levels, end=300, privileged=True):
    d = root / name
    d.mkdir(parents=True)
    stages = [{"difficulty": 0.2 * (i + 1)} for i in range(3)]
    cfg = {
        "preset": "oracle",
        "privileged": privileged,
        "run": {"seed": seed},
        "curriculum": {"stages": stages},
        "reward": {"mode": "oracle"},
    }
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    (d / "eval.jsonl").write_text(
        "".join(
            json.dumps({"env_steps": s, "success_rate": v, "episodes": 10, "ci95": [v / 2, v]})
            + "\n"
            for s, v in evals
        )
    )
    (d / "curriculum.jsonl").write_text(
        "".join(json.dumps({"env_steps": s, "stage": k}) + "\n" for k, s in levels)
    )
    rows = []
    for step in range(50, end + 1, 50):
        stage = max([0] + [k for k, s in levels if s <= step])
        rows.append(
            {
                "env_steps": step,
                "curriculum_stage": stage,
                "curriculum_rolling_success": round(step / 1000, 3),
            }
        )
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return d


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_log_figures_carry_exactly_the_logged_numbers(tmp_path):
    sweep = tmp_path / "sweep" / "trials"
    _run(sweep, "rmtl-seed0", 0, [(100, 0.1), (200, 0.5), (300, 0.9)], [(1, 100), (2, 250)])
    _run(sweep, "rmtl-seed1", 1, [(100, 0.3), (200, 0.7)], [(1, 150)], end=200)
    _run(tmp_path, "other", 5, [(100, 0.0)], [], end=100, privileged=False)
    out = tmp_path / "figs"
    files = make_figures([tmp_path / "sweep", tmp_path / "other"], out)
    for f in ("success_vs_steps.png", "rc_progression.png"):
        assert f in files and (out / f).stat().st_size > 10_000
    rows = _csv(out / "success_vs_steps.csv")
    got = {
        (r["group"], int(r["seed"]), int(r["env_steps"])): float(r["success_rate"]) for r in rows
    }
    assert got == {
        ("rmtl", 0, 100): 0.1,
        ("rmtl", 0, 200): 0.5,
        ("rmtl", 0, 300): 0.9,
        ("rmtl", 1, 100): 0.3,
        ("rmtl", 1, 200): 0.7,
        ("oracle", 5, 100): 0.0,
    }  # sweep trials grouped by their name; a lone run by its preset
    assert {r["privileged"] for r in rows if r["group"] == "rmtl"} == {"True"}
    levels = {
        (r["run"], int(r["level"])): (int(r["entered_at"]), int(r["env_steps"]))
        for r in _csv(out / "rc_levels.csv")
    }
    assert levels == {
        ("rmtl-seed0", 1): (0, 100),
        ("rmtl-seed0", 2): (100, 150),
        ("rmtl-seed0", 3): (250, 50),
        ("rmtl-seed1", 1): (0, 150),
        ("rmtl-seed1", 2): (150, 50),
        ("other", 1): (0, 100),
    }
    prog = [r for r in _csv(out / "rc_progression.csv") if r["run"] == "rmtl-seed0"]
    assert [(int(r["env_steps"]), int(r["level"])) for r in prog][:4] == [
        (50, 1),
        (100, 2),
        (150, 2),
        (200, 2),
    ]
    assert float(prog[-1]["rolling_level_success"]) == 0.3
    md = (out / "figures.md").read_text()
    assert "success_vs_steps.png" in md and "Not made" in md


def test_a_stage2_run_is_plotted_after_its_workers_steps(tmp_path):
    from rmtl.eval.figures import run_record

    w = _run(tmp_path, "worker", 0, [(100, 0.5), (300, 0.9)], [])
    ck = w / "checkpoints" / "step_000000280"
    ck.mkdir(parents=True)
    (ck / "state.json").write_text(json.dumps({"env_steps": 281}))
    s2 = _run(tmp_path, "manager", 0, [(50, 0.8), (100, 0.95)], [], end=100)
    cfg = yaml.safe_load((s2 / "config.yaml").read_text())
    cfg.update(selector={"kind": "manager"}, stage2={"worker": str(ck)})
    (s2 / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert run_record(s2)["curve"] == [(331, 0.8), (381, 0.95)]  # state.json's env steps
    (ck / "state.json").unlink()  # rotated away: the folder's name
    assert run_record(s2)["curve"] == [(330, 0.8), (380, 0.95)]
    assert run_record(w)["step_offset"] == 0
    out = tmp_path / "figs"
    make_figures([s2], out)
    rows = _csv(out / "success_vs_steps.csv")
    assert [(int(r["env_steps"]), int(r["total_env_steps"])) for r in rows] == [
        (50, 330),
        (100, 380),
    ]
    # the curriculum figure is the worker's: Stage 2 starts at the last level's starts
    make_figures([w, s2], tmp_path / "both")
    assert {r["run"] for r in _csv(tmp_path / "both" / "rc_levels.csv")} == {"worker"}
    assert (
        "not drawn (no reverse curriculum): manager"
        in (tmp_path / "both" / "figures.md").read_text()
    )


def test_the_band_is_min_to_max_over_seeds_on_a_common_grid():
    grid, ys = _aligned([[(0, 0.0), (100, 1.0)], [(0, 0.2), (50, 0.4), (100, 0.6), (150, 0.9)]])
    np.testing.assert_array_equal(grid, [0, 50, 100])  # up to the shortest curve's end
    np.testing.assert_allclose(ys, [[0.0, 0.5, 1.0], [0.2, 0.4, 0.6]])
    np.testing.assert_allclose(ys.mean(0), [0.1, 0.45, 0.8])


def test_level_spans_of_a_run_that_never_advanced(tmp_path):
    rec = run_record(_run(tmp_path, "r", 0, [(50, 0.0)], [], end=200))
    assert level_spans(rec) == [{"level": 1, "entered_at": 0, "env_steps": 200}]


def test_behaviour_bars_are_the_compare_rows(tmp_path):
    src = Path(__file__).parents[2] / "docs" / "tasks" / "pp-stage2"
    out = tmp_path / "figs"
    make_figures([src], out)
    assert json.loads((out / "behaviour.json").read_text()) == json.loads(
        (src / "compare.json").read_text()
    )
    assert (out / "behaviour.png").stat().st_size > 10_000


def test_policy_figures_on_a_trained_run(tmp_path):
    from rmtl.train.run import run_training
    from tests.train.test_train import tiny

    run_training(tiny("surrogate", tmp_path, "eval.every_steps=0"), argv=["t"])
    out = tmp_path / "figs"
    assert (
        cli_main(["figures", str(tmp_path / "run"), "--out", str(out), "--story-episodes", "2"])
        == 0
    )
    snap = json.loads((out / "per_view_snapshot.json").read_text())
    assert len(snap["scores"]) == len(snap["views"]) == 6
    assert snap["mean"] == pytest.approx(np.mean(snap["scores"]))
    assert snap["raw_reward"] == pytest.approx(snap["mean"])  # the step's reward: the views' mean
    story = json.loads((out / "multiview_story.json").read_text())
    assert 1 <= len(story["episodes"]) <= 2 and [e["seed"] for e in story["episodes"]][0] in (0, 1)
    for e in story["episodes"]:
        pv = np.asarray(e["per_view"])
        np.testing.assert_allclose(e["mean_of_views"], pv.mean(1))
        np.testing.assert_allclose(e["raw"], e["mean_of_views"])
        np.testing.assert_allclose(e["wide_view"], pv[:, story["views"].index("wide_view")])
        assert min(e["dense_rescaled"]) == 0.0 and max(e["dense_rescaled"]) == 1.0
        assert len(e["phase"]) == len(pv)
    for f in ("per_view_snapshot.png", "multiview_story.png"):
        assert (out / f).stat().st_size > 10_000


def test_bad_paths_are_one_line(tmp_path, capsys):
    with pytest.raises(RmtlError, match="no such folder"):
        make_figures([tmp_path / "nope"], tmp_path / "o")
    (tmp_path / "empty").mkdir()
    assert cli_main(["figures", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "found no run directory" in err[0]


def test_a_runs_own_success_curve_draws_a_run_without_rolling_success_yet(tmp_path):
    from rmtl.eval.plots import plot_training

    d = _run(tmp_path, "r", 0, [(100, 0.2)], [])  # metrics rows without rolling success
    row = {"env_steps": 100, "success_rate": 0.2, "ci95": [0.1, 0.3], "episodes": 10}
    (d / "eval.jsonl").write_text(json.dumps({**row, "difficulty": 1.0}) + "\n")
    assert plot_training(d, "r", tag=" [PRIVILEGED reward]", levels=3).stat().st_size > 10_000


def test_step_of_a_checkpoint_folder():
    from rmtl.run.checkpoint import step_of

    assert step_of(Path("x/step_000280576")) == 280576
    assert step_of(Path("x/step_abc")) is None and step_of(Path("x/latest")) is None


def test_legend_outside_sits_right_of_the_axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rmtl.eval.plots import legend_outside

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label="a")
    leg = legend_outside(ax)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert leg.get_window_extent(renderer).x0 > ax.get_window_extent(renderer).x1
    plt.close(fig)


def _damage(run: Path, how: str) -> None:
    if how == "eval_no_success":
        with open(run / "eval.jsonl", "a") as f:
            f.write(json.dumps({"env_steps": 400, "episodes": 10}) + "\n")
    elif how == "eval_null":
        with open(run / "eval.jsonl", "a") as f:
            f.write(json.dumps({"env_steps": 400, "success_rate": None}) + "\n")
    elif how == "config_not_yaml":
        (run / "config.yaml").write_text("a: [unclosed\n")
    elif how == "config_not_mapping":
        (run / "config.yaml").write_text("- 1\n- 2\n")
    elif how == "metrics_no_stage":
        with open(run / "metrics.jsonl", "a") as f:
            f.write(json.dumps({"env_steps": 400}) + "\n")
    elif how == "metrics_not_utf8":
        with open(run / "metrics.jsonl", "ab") as f:
            f.write(b'{"env_steps": 4\xff}\n')


@pytest.mark.parametrize(
    "how, needle",
    [
        ("eval_no_success", "eval.jsonl:3: success_rate missing or not a number"),
        ("eval_null", "eval.jsonl:3: success_rate missing or not a number"),
        ("config_not_yaml", "config.yaml: not a readable YAML file"),
        ("config_not_mapping", "config.yaml: the top level must be a mapping"),
        ("metrics_no_stage", "metrics.jsonl:7: curriculum_stage missing"),
        ("metrics_not_utf8", "metrics.jsonl:7: not UTF-8"),
    ],
)
def test_damaged_runs_are_one_line_and_write_nothing(tmp_path, how, needle):
    run = _run(tmp_path / "runs", "a-seed0", 0, [(100, 0.2), (300, 0.5)], [(1, 120)])
    _damage(run, how)
    out = tmp_path / "figs"
    with pytest.raises(RmtlError, match=re.escape(needle)):
        make_figures([tmp_path / "runs"], out)
    assert not out.exists()


@pytest.mark.parametrize("content", ["{broken", '{"a": 1}'])
def test_a_damaged_compare_json_is_one_line(tmp_path, content):
    d = tmp_path / "cmp"
    d.mkdir()
    (d / "compare.json").write_text(content)
    (d / "compare.md").write_text("")
    with pytest.raises(RmtlError, match="compare.json"):
        make_figures([d], tmp_path / "figs")
    assert not (tmp_path / "figs").exists()


def test_a_story_that_is_missing_or_an_oracle_run_fails_before_any_figure(tmp_path):
    run = _run(tmp_path / "runs", "a-seed0", 0, [(100, 0.2)], [(1, 120)])
    out = tmp_path / "figs"
    with pytest.raises(RmtlError, match="--story .*not a run directory"):
        make_figures([tmp_path / "runs"], out, story=tmp_path / "nope")
    with pytest.raises(RmtlError, match="reward.mode oracle"):
        make_figures([tmp_path / "runs"], out, story=run)
    assert not out.exists()


def test_eval_json_to_a_folder_fails_before_the_evaluation(tmp_path, capsys):
    assert cli_main(["eval", str(tmp_path), "--episodes", "2", "--json", str(tmp_path)]) == 2
    assert "a folder; give a file name" in capsys.readouterr().err


def test_compare_md_prints_no_shares_or_agreement_for_a_policy_that_sees_no_micro_task():
    from rmtl.eval.compare import markdown

    row = {
        "label": "non-hierarchical worker",
        "ci95": [0.8, 0.9],
        "success_rate": 0.85,
        "phase_names": ["approach", "align", "grasp"],
        "phase_share": [0.5, 0.3, 0.2],
        "mean_steps_to_success": 20.0,
        "agreement": 1.0,
        "outcome_keys": [],
        "episodes": 10,
        "seed": 0,
        "difficulty": 1.0,
        "task": "fetch_lift",
    }
    seen = markdown([{**row, "sees_micro_task": True}])
    assert "approach 0.50" in seen and "| 1.000 |" in seen
    blind = markdown([{**row, "sees_micro_task": False}])
    assert "approach 0.50" not in blind and "1.000" not in blind
    assert blind.count("— (sees no micro-task)") == 2
    assert "approach 0.50" in markdown([row])  # rows written before the field: as they were


def test_level_entries_close_together_share_one_label_and_runs_of_one_name_are_told_apart():
    from rmtl.eval.figures import _clusters, _run_label, label_runs

    entries = [
        {"level": 2, "entered_at": 50_000},
        {"level": 3, "entered_at": 60_000},
        {"level": 4, "entered_at": 65_000},
        {"level": 5, "entered_at": 200_000},
    ]
    assert _clusters(entries, 300_000) == [(50_000, 2, 4), (200_000, 5, 5)]
    assert _clusters(entries, 10_000_000) == [(50_000, 2, 5)]
    assert _clusters([], 1) == []
    recs = label_runs(
        [
            {"run": "a-seed0", "path": "/x/stage1/trials/a-seed0", "privileged": True},
            {"run": "a-seed0", "path": "/x/old/a-seed0", "privileged": False},
            {"run": "b-seed0", "path": "/x/stage1/trials/b-seed0", "privileged": False},
        ]
    )
    assert [_run_label(r) for r in recs] == [
        "stage1/a-seed0 (PRIVILEGED)",
        "old/a-seed0",
        "b-seed0",
    ]


def test_the_curriculum_figure_names_only_the_runs_it_draws(tmp_path, monkeypatch):
    from rmtl.eval import figures

    sweep = tmp_path / "sweep" / "trials"
    _run(sweep, "rmtl-seed0", 0, [(100, 0.1), (200, 0.5)], [(1, 100)], end=200)
    titles = {}
    real = figures.rc_figure

    def spy(records, out, title):
        titles["rc"] = title
        return real(records, out, title)

    monkeypatch.setattr(figures, "rc_figure", spy)
    run = sweep / "rmtl-seed0"
    import yaml

    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg.setdefault("curriculum", {})["enabled"] = False
    nocur = sweep / "no_curriculum-seed0"
    import shutil

    shutil.copytree(run, nocur)
    (nocur / "config.yaml").write_text(yaml.safe_dump(cfg))
    figures.make_figures([tmp_path / "sweep"], tmp_path / "figs")
    assert titles["rc"].startswith("curriculum progression: rmtl\n")
    assert "not drawn, no reverse curriculum: no_curriculum-seed0" in titles["rc"]


def test_the_behaviour_legend_gives_roles_agreement_and_what_a_policy_sees():
    from rmtl.eval.compare import legend_label

    base = {
        "label": "learned manager (paper/stage2_rmtl, manager-seed0) [PRIVILEGED reward]",
        "preset": "paper/stage2_rmtl",
        "checkpoint": "/x/manager-seed0/checkpoints/step_000000160",
    }
    r = {**base, "role": "learned manager", "agreement": 0.8951, "privileged_reward": True}
    assert legend_label(r) == (
        "learned manager (paper/stage2_rmtl, manager-seed0); agreement with the rule 0.895 "
        "[PRIVILEGED reward]"
    )
    rule = {**base, "role": "rule (same worker)", "agreement": 1.0, "privileged_reward": False}
    assert legend_label(rule) == "rule (same worker) (paper/stage2_rmtl, manager-seed0)"
    blind = {**rule, "sees_micro_task": False, "role": "non-hierarchical worker"}
    assert legend_label(blind).endswith("; sees no micro-task")
    plain = {k: v for k, v in r.items() if k != "role"}  # plain rmtl compare: no roles
    assert legend_label(plain).startswith("learned manager (paper/stage2_rmtl, manager-seed0);")


def test_rmtl_score_marks_the_surrogate_privileged_and_a_single_prompt_background(tmp_path):
    from rmtl.cli import main

    for preset, extra in (
        ("surrogate", []),
        ("ablations/single_prompt_6views", ["vlm.model=surrogate", "privileged=true"]),
    ):
        out = tmp_path / f"{preset.replace('/', '_')}.png"
        args = ["score", preset, "--set", "render.views=[front]", "--out", str(out)]
        for o in extra:
            args += ["--set", o]
        assert main(args) == 0
        data = json.loads(out.with_suffix(".json").read_text())
        assert "PRIVILEGED" in data["title"]
        assert data["single_prompt"] == (preset != "surrogate")
