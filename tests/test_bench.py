"""The prepared benchmarks run (reduced) in the suite, so they cannot rot before they are needed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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
    assert tr["pickle_step_ms"] > 0 and tr["shared_step_ms"] > 0 and tr["ratio"] > 0
    assert "ratio pickled/shared" in proc.stdout
