"""`rmtl compare --sweep`'s table over seeds, checked by hand on stubbed evaluations."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from rmtl.sweep.run import write_state
from rmtl.sweep.spec import Resources, Trial
from rmtl.sweep.stage2_compare import evaluate_sweep, markdown, summarise

# success by target: seed 0 and 1 share one Stage-1 worker (evaluated once), seed 2 unfinished
RATES = {"m-seed0": 0.90, "m-seed0@rule": 0.94, "m-seed1": 0.96, "m-seed1@rule": 0.95}
WORKER_RATE = 0.97


def _sweep(tmp_path):
    sweep = tmp_path / "sw"
    worker = tmp_path / "w" / "checkpoints" / "step_000000100"
    worker.mkdir(parents=True)
    trials = [
        Trial(name=f"m-seed{s}", group="m", seed=s, preset="stage2", overrides=[],
              resources=Resources(), worker="w")
        for s in range(3)
    ] + [Trial(name="plain-seed0", group="plain", seed=0, preset="oracle", overrides=[],
               resources=Resources())]  # fmt: skip
    sweep.mkdir()
    (sweep / "sweep.yaml").write_text("name: sw\n")
    (sweep / "trials.json").write_text(json.dumps([t.model_dump(mode="json") for t in trials]))
    for s in range(3):
        run = sweep / "trials" / f"m-seed{s}"
        run.mkdir(parents=True)
        cfg = {"privileged": True, "selector": {"epsilon": 0.2}, "stage2": {"worker": str(worker)}}
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
        # rows of 100k..200k: only those after 150k are in the last 50k
        rows = [
            {"env_steps": 100_000, "manager_later_when_far": 0.9},
            {"env_steps": 160_000, "manager_later_when_far": 0.1 + 0.1 * s,
             "worker_kl_to_stage1_on_rule": 0.01, "worker_kl_to_stage1_off_rule": None},
            {"env_steps": 200_000, "manager_later_when_far": 0.2 + 0.1 * s,
             "worker_kl_to_stage1_on_rule": 0.03, "worker_kl_to_stage1_off_rule": 0.5},
        ]  # fmt: skip
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        if s < 2:
            write_state(sweep, f"m-seed{s}", {"status": "done", "attempts": []})
    return sweep, worker


def _stub(calls):
    def compare(targets, episodes, seed, difficulty, n_envs, warn, keep_episodes=False):
        calls.append(targets)
        out = []
        for t in targets:
            name = t.split("/trials/")[-1] if "/trials/" in t else None
            rate = RATES[name] if name else WORKER_RATE
            out.append(
                {"target": t, "episodes": episodes, "seed": seed, "difficulty": difficulty,
                 "success_rate": rate, "agreement": 0.9 if name and "@" not in name else 1.0,
                 "phase_names": ["approach", "align", "grasp"]}
            )  # fmt: skip
        return out

    return compare


def test_table_over_seeds_by_hand(tmp_path):
    sweep, worker = _sweep(tmp_path)
    calls = []
    recs = evaluate_sweep(sweep, tmp_path / "out", 100, 0, 1.0, 2, compare=_stub(calls))
    assert [r["name"] for r in recs] == ["m-seed0", "m-seed1"]  # seed 2 not done, plain no worker
    assert calls.count([f"{worker}@rule"]) == 1  # the shared Stage-1 worker: evaluated once
    assert len(calls) == 3
    # the last 50k env steps: rows at 160k and 200k
    assert recs[0]["manager_later_when_far"] == pytest.approx(0.15)
    assert recs[1]["manager_later_when_far"] == pytest.approx(0.25)
    assert recs[0]["worker_kl_to_stage1_on_rule"] == pytest.approx(0.02)
    assert recs[0]["worker_kl_to_stage1_off_rule"] == pytest.approx(0.5)  # None rows skipped
    assert recs[0]["epsilon_later"] == pytest.approx(0.2 * 2 / 3)
    (g,) = summarise(recs)
    # choice = manager - same worker: -0.04, +0.01; fine-tuning: -0.03, -0.02
    assert g["choice_per_seed"] == pytest.approx([-0.04, 0.01])
    assert g["finetune_per_seed"] == pytest.approx([-0.03, -0.02])
    half = 12.706 * math.sqrt(((-0.04 + 0.015) ** 2 + (0.01 + 0.015) ** 2) / 1) / math.sqrt(2)
    m, lo, hi = g["choice"]
    assert m == pytest.approx(-0.015) and lo == pytest.approx(-0.015 - half)
    assert hi == pytest.approx(-0.015 + half)  # not clipped at 0: a difference
    m, lo, hi = g["success"]["Stage-1 worker @rule"]
    assert m == pytest.approx(0.97) and lo == pytest.approx(0.97) and hi == pytest.approx(0.97)
    assert g["agreement"] == pytest.approx(0.9) and g["later_when_far"] == pytest.approx(0.2)
    md = markdown([g])
    assert "| m (PRIVILEGED) | 2 |" in md and "-1.5 [" in md and "20.0% (13.3%)" in md
    assert "seed 0: 0.900 / 0.940 / 0.970, seed 1: 0.960 / 0.950 / 0.970" in md
    # a rerun reuses every file; other episodes evaluate again
    evaluate_sweep(sweep, tmp_path / "out", 100, 0, 1.0, 2, compare=_stub(calls))
    assert len(calls) == 3
    evaluate_sweep(sweep, tmp_path / "out", 50, 0, 1.0, 2, compare=_stub(calls))
    assert len(calls) == 6
