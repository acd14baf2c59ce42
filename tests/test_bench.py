"""The prepared benchmarks run (reduced) in the suite, so they cannot rot before they are needed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench(script: str, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    """``python bench/SCRIPT ARGS`` from the repository root, headless GL."""
    return subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
    )


@pytest.mark.slow
def test_gpu_bench_dry_run_writes_every_figure(tmp_path):
    out = tmp_path / "gpu.json"
    env = {**os.environ, "PYTHON": sys.executable, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(
        ["bash", str(ROOT / "bench" / "gpu.sh"), "--dry-run", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["dry_run"] is True and res["wall_s"] > 0
    vlm = res["vlm"]
    assert vlm["gflop_per_image"] > 0 and vlm["image_params"] > 0
    assert [r["batch"] for r in vlm["runs"]] == [2, 4]
    assert all(r["img_per_s"] > 0 for r in vlm["runs"])
    kinds = [r["kind"] for r in res["pipeline"]]
    assert kinds[0].startswith("render-bound") and "synchronous" in kinds[1]
    assert "overlapped" in kinds[2]
    for r in res["pipeline"]:
        assert r["steps_per_s"] > 0 and r["env_steps"] > 0
    assert res["pipeline"][2]["ratio_to_bound"] > 0
    student = json.loads((tmp_path / "gpu-student.json").read_text())
    assert student["flop_ratio_per_image"] > 1000 and student["cpu_img_per_s_1_thread"] > 0
    assert "| overlapped" in proc.stdout  # the table


def test_pipeline_bench_transport_probe(tmp_path):
    out = tmp_path / "p.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench" / "pipeline.py"),
            "--skip-pipeline",
            "--envs",
            "2",
            "--views",
            "2",
            "--px",
            "32",
            "--transport-steps",
            "8",
            "--json",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    tr = json.loads(out.read_text())["transport"]
    assert tr["mb_per_step"] == 2 * 2 * 32 * 32 * 3 / 1e6
    assert tr["pickle_step_ms"] > 0 and tr["shared_step_ms"] > 0
    # the ratio is reported only where both costs rise above the no-frames floor's noise
    if tr["pickle_ms"] > 0 and tr["shared_ms"] > 0:
        assert tr["ratio"] == pytest.approx(tr["pickle_ms"] / tr["shared_ms"])
    else:
        assert tr["ratio"] is None
    assert "ratio pickled/shared" in proc.stdout


def test_pp_failures_classifies_synthetic_episodes(monkeypatch):
    """bench/pp_failures.py's breakdown on hand-made episodes (no policy: evaluate is stubbed)."""
    import importlib.util
    from types import SimpleNamespace

    spec = importlib.util.spec_from_file_location("pp_failures", ROOT / "bench" / "pp_failures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    # per step: (goal distance, micro-task, lift height, grasped, grip-cube distance)
    episodes = [
        [(0.2, 0, 0.0, False, 0.2), (0.04, 3, 0.1, True, 0.01)],  # success
        [(0.2, 0, 0.0, False, 0.1), (0.25, 1, 0.0, False, 0.1), (0.3, 1, -0.4, False, 0.3)],
        [(0.2, 0, 0.0, False, 0.1), (0.2, 2, 0.0, True, 0.01), (0.07, 3, 0.05, True, 0.01)],
        [(0.2, 0, 0.0, False, 0.3), (0.2, 0, 0.0, False, 0.2)],  # never touched the cube
    ]
    keys = ("goal_distance", "phase", "lift_height", "grasped", "distance")

    def fake_evaluate(model, cfg, obs_rms, n, seed, d, on_step):
        for ep, steps in enumerate(episodes):
            for s in steps:
                on_step(ep, {f"rmtl/{k}": v for k, v in zip(keys, s)})
        return SimpleNamespace(episode_success=[True, False, False, False]), None

    cfg = SimpleNamespace(task="fetch_pick_place")
    monkeypatch.setattr(mod, "load_checkpoint_for_eval", lambda run, warn: (cfg, 0, 0, 0))
    monkeypatch.setattr(mod, "evaluate", fake_evaluate)
    b = mod.breakdown(Path("run"), 4, 0, 1.0)
    assert (b["successes"], b["floor"], b["moved_ungrasped"], b["carried"]) == (1, 1, 1, 1)
    assert b["first_move_in"] == {"approach": 0, "align": 1, "grasp": 0, "transport": 0}
    assert b["first_move_grip_cm"] == [pytest.approx(10.0)]
    assert b["carried_nearest"] == {"<5 cm": 0, "5-10 cm": 1, ">=10 cm": 0}


def test_pixel_runs_table_reads_runs_beside_their_teachers(tmp_path):
    import yaml

    def run(d, seed, evals, last):
        d.mkdir(parents=True)
        (d / "config.yaml").write_text(yaml.safe_dump({"run": {"seed": seed}}))
        (d / "eval.jsonl").write_text(
            "".join(
                json.dumps(
                    {"env_steps": s, "success_rate": v, "reached_rate": 0.5,
                     "grasped_rate": 0.25, "lifted_rate": 0.125}
                ) + "\n"
                for s, v in evals
            )
        )  # fmt: skip
        if last:
            (d / "metrics.jsonl").write_text(json.dumps(last) + "\nnot json\n")

    last = {"env_steps": 500, "curriculum_stage": 0, "rolling_success_100": 0.0,
            "share_approach": 0.1, "share_grasp": 0.9}  # fmt: skip
    run(tmp_path / "student", 3, [(100, 0.0), (200, 0.1), (300, 0.2)], last)
    run(tmp_path / "teacher-3", 3, [(100, 0.5), (200, 0.8)], None)
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "pixel_runs_table.py"), "--runs",
         str(tmp_path / "student"), "--teacher", str(tmp_path / "teacher-{seed}")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "| 3 | 200 | 0.10 | 0.80 | 0.50 / 0.25 / 0.12 |" in out
    assert "| 3 | 300 | 0.20 | — |" in out
    assert "micro-task shares approach 0.10, grasp 0.90" in out
    assert (
        "seed 3, last shared step 200: student 0.10 vs teacher 0.80, ratio 0.125, gap 70 points"
        in out
    )


def test_reward_api_bench_prints_its_ratio():
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench" / "reward_api.py"),
            "--size",
            "32",
            "--steps",
            "5",
            "--blocks",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ratio wrapper / bare:" in proc.stdout


def test_offpolicy_table_counts_steps_to_each_level_and_the_ratio(tmp_path):
    def run(d, algo, evals, time_s):
        d.mkdir()
        (d / "config.yaml").write_text(
            f"worker: {{algo: {algo}}}\nrun: {{seed: 0}}\nrender: {{views: [a, b, c, d, e, f]}}\n"
        )
        (d / "eval.jsonl").write_text(
            "".join(json.dumps({"env_steps": s, "success_rate": v}) + "\n" for s, v in evals)
        )
        (d / "metrics.jsonl").write_text(json.dumps({"env_steps": 200_000, "time_s": time_s}))

    run(tmp_path / "ppo", "ppo", [(100_000, 0.5), (200_000, 0.92)], 500.0)
    run(tmp_path / "sac", "sac", [(10_000, 0.6), (20_000, 0.96)], 4000.0)
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "offpolicy_table.py"),
         "--group", f"PPO={tmp_path / 'ppo'}", "--group", f"SAC={tmp_path / 'sac'}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "| PPO | 0 | ppo | 100k | 200k | never | 0.92 | 0.92 (200k) | 250 s | 1,200,000 |" in out
    assert "| SAC | 0 | sac | 10k | 20k | 20k | 0.96 | 0.96 (20k) | 2000 s | 120,000 |" in out
    assert "ratio (median env steps to 90%, PPO / SAC): 10.00" in out


def test_distill_coverage_prints_where_each_rollout_kind_goes():
    proc = _bench("distill_coverage.py", "--rollouts", "2")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = {
        line.split("|")[1].strip(): [float(x) for x in line.split("|")[2:-1]]
        for line in proc.stdout.splitlines()
        if line.startswith("| ") and not line.startswith("| source")
    }
    assert set(rows) == {"expert", "failed", "noisy", "random", "wander"}
    assert rows["expert"][1] < 0.02  # the expert reaches the cube; random actions never do
    assert rows["wander"][0] > rows["random"][0]  # wander carries the arm further from its start


def test_worker_memory_bench_prints_both_and_the_ratio():
    args = ["--envs", "1", "--views", "1", "--resolution", "32", "--steps", "2"]
    proc = _bench("worker_memory.py", *args)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [line for line in proc.stdout.splitlines() if line.startswith(("| sb3", "| rmtl"))]
    assert len(rows) == 2, proc.stdout
    ratio = [line for line in proc.stdout.splitlines() if line.startswith("ratio rmtl/sb3")]
    private = float(ratio[0].split("private memory ")[1].split(",")[0])
    assert private < 0.8, proc.stdout  # measured 0.41 (4 workers, 6 views at 96 px)


def test_distill_cost_counts_every_refresh_rounds_labels_and_training():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from distill_cost import whole_run
    finally:
        sys.path.remove(str(ROOT / "bench"))
    base = {"data": {"teacher_images": 100}, "training": {"train_frames": 90, "epochs": 2}}
    w = whole_run(base, s_flops=1.0, t_flops=10.0, steps=50, views=2)
    assert w["student_flop"] == {
        "labelling": 1000.0,
        "training": 540.0,
        "run": 100.0,
        "refresh_policies": 0.0,
    }
    assert w["paper_flop"] == 1000.0 and w["refresh_rounds"] == 0
    assert w["ratio_paper_over_student"] == 1000.0 / 1640.0
    assert w["teacher_images_for_ratio_100"] == 0  # training and the run alone cost > 1/100
    # paper: 5e5 steps x 2 views x 10 = 1e7 FLOP, 1/100 of it 1e5; training 0.54, the run 1000
    cheap = whole_run(base, s_flops=0.001, t_flops=10.0, steps=500_000, views=2)
    budget = cheap["teacher_images_for_ratio_100"]
    assert budget == int((1e5 - 0.54 - 1000.0) / 10.0)
    at_budget = {**base, "data": {"teacher_images": budget}}
    over = {**base, "data": {"teacher_images": budget + 1}}
    assert whole_run(at_budget, 0.001, 10.0, 500_000, 2)["ratio_paper_over_student"] >= 100
    assert whole_run(over, 0.001, 10.0, 500_000, 2)["ratio_paper_over_student"] < 100
    refreshed = {
        "data": {"teacher_images": 100, "teacher_images_total": 160},
        "training": {"train_frames": 90, "epochs": 2},
        "refresh_history": [{"training": {"train_frames": 120, "epochs": 1}}],
        "refresh": {"training": {"train_frames": 150, "epochs": 1}},
    }
    w = whole_run(refreshed, s_flops=1.0, t_flops=10.0, steps=50, views=2)
    assert w["teacher_images"] == 160 and w["refresh_rounds"] == 2
    assert w["student_flop"]["labelling"] == 1600.0
    assert w["student_flop"]["training"] == 3.0 * (180 + 120 + 150)
    # at the same success: a 50-step student run against a 300-step paper run, and the 40 steps
    # that trained the refresh's policy count through the student
    w = whole_run(base, 1.0, 10.0, steps=50, views=2, paper_steps=300, policy_steps=40)
    assert w["paper_flop"] == 6000.0
    assert w["student_flop"] == {
        "labelling": 1000.0,
        "training": 540.0,
        "run": 100.0,
        "refresh_policies": 80.0,
    }
    assert w["ratio_paper_over_student"] == 6000.0 / 1720.0
    assert whole_run(base, 1.0, 10.0, 50, 2)["paper_steps"] == 50  # default: the run's own length
    # the allowance shrinks by what the policies cost: 200k steps x 2 views x 0.001 = 400 FLOP
    cheap = whole_run(base, 0.001, 10.0, 500_000, 2, policy_steps=200_000)
    assert cheap["teacher_images_for_ratio_100"] == int((1e5 - 0.54 - 1000.0 - 400.0) / 10.0)


def test_student_precision_bench_compares_fp32_and_bf16_on_expert_frames(tmp_path):
    """bench/student_precision.py on the shipped lift student: both speeds and their ratio, and
    bf16 really runs (its rewards move, by less than the fp32 rewards' spread over steps)."""
    out = tmp_path / "p.json"
    proc = _bench(
        "student_precision.py",
        "docs/distill/students/lift-s96-refresh0",
        *("--episodes", "1", "--batch", "12", "--blocks", "1", "--json", str(out)),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ratio bf16/fp32" in proc.stdout
    got = json.loads(out.read_text())
    assert got["img_per_s"]["fp32"] > 0 and got["img_per_s"]["bf16"] > 0
    assert got["episodes"] == 2 and got["views"] == 6  # one expert, one failed
    per_view = got["per_view_reward"]
    assert 0 < per_view["max_abs_diff"] < per_view["fp32_spread"]
