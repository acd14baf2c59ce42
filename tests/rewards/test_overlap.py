"""Overlapped scoring (``vlm.overlap``) is the synchronous path, bit for bit, only sooner.

Same seed, both paths: the same rewards into PPO's buffer, the same metrics rows, the same policy
parameters and checkpointed episode state -- on the smoke preset (frames through the shared
frame ring, a simulated VLM slow enough that scores really arrive late), on the surrogate
preset, and on a Stage-2 run; and a run stopped mid-rollout with scores in flight checkpoints
exactly what the synchronous run checkpoints.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from rmtl.run import checkpoint as ck
from rmtl.train.callbacks import TIMING_COLUMNS
from rmtl.train.run import run_training
from rmtl.train.stage1 import Stage1Trainer
from tests.train.test_train import _set_budget, rows, tiny

# a VLM with a GPU's shape: 20 ms per 4 images, spent asleep (scores arrive steps late)
SIMULATED = [
    "vlm.model=simulated",
    "vlm.simulated.latency_s=0.02",
    "vlm.simulated.images=4",
    "vlm.simulated.image_size=32",
]


def _metrics(run):
    if not (run / "metrics.jsonl").exists():  # stopped before its first rollout ended
        return []
    return [
        {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows(run / "metrics.jsonl")
    ]


def _same_runs(a, b):
    """Two run directories hold the same training: metrics, parameters, episode state."""
    assert _metrics(a) == _metrics(b)
    ca, cb = ck.latest_checkpoint(a), ck.latest_checkpoint(b)
    ma, mb = ck.load_checkpoint_for_eval(ca)[1], ck.load_checkpoint_for_eval(cb)[1]
    assert ma.num_timesteps == mb.num_timesteps
    for pa, pb in zip(ma.policy.parameters(), mb.policy.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    ea, eb = ck.read_episodes(ca), ck.read_episodes(cb)
    for key in ("returns", "lengths", "count"):
        np.testing.assert_array_equal(ea["monitor"][key], eb["monitor"][key])
    _assert_tree_equal(ea["reward"]["shaper"], eb["reward"]["shaper"])
    for key in ("last_finite", "prev_phase", "prev_raw", "prev_reward"):
        np.testing.assert_array_equal(ea["reward"][key], eb["reward"][key])
    assert ck.read_state(ca)["reward"] == ck.read_state(cb)["reward"]  # calibration, counts


def _assert_tree_equal(x, y):
    if isinstance(x, dict):
        assert x.keys() == y.keys()
        for k in x:
            _assert_tree_equal(x[k], y[k])
    elif isinstance(x, (list, tuple)) and not (x and isinstance(x[0], (int, float))):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            _assert_tree_equal(u, v)
    else:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


class _Spy(BaseCallback):
    """Records how many steps the reward wrapper returned before their scores were in."""

    seen: dict = {}

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        w = self.model.get_env()
        while not hasattr(w, "deferred_steps"):
            w = w.venv
        _Spy.seen[w.overlapped] = w.deferred_steps


CASES = {
    # frames rendered in worker processes into the shared ring, scored by the slow simulated VLM
    "smoke-simulated-subproc": ("smoke", [*SIMULATED, "env.vec_env=subproc"]),
    # the PRIVILEGED surrogate (state embeddings; no frames), in-process envs
    "surrogate": ("surrogate", []),
}


@pytest.mark.parametrize("case", list(CASES))
def test_overlapped_training_is_bit_identical(case, tmp_path, monkeypatch):
    preset, extra = CASES[case]
    common = [*extra, "env.max_episode_steps=30", "run.checkpoint_every=0", "eval.every_steps=0"]
    _Spy.seen = {}
    monkeypatch.setattr(Stage1Trainer, "stage_callbacks", lambda self: [_Spy()])
    run_training(tiny(preset, tmp_path / "sync", *common, "vlm.overlap=false"), argv=["t"])
    run_training(tiny(preset, tmp_path / "over", *common, "vlm.overlap=true"), argv=["t"])
    _same_runs(tmp_path / "sync" / "run", tmp_path / "over" / "run")
    assert _Spy.seen[False] == 0
    if case.startswith("smoke"):
        assert _Spy.seen[True] > 0  # scores really were in flight while the envs stepped


def test_stage2_overlapped_is_bit_identical(tmp_path):
    from rmtl.train.stage2 import stage2_config
    from tests.train.test_stage2 import S2

    run_training(tiny("surrogate", tmp_path / "w", "eval.every_steps=0"), argv=["t"])
    worker = tmp_path / "w" / "run"
    common = [
        *S2,
        "stage2.freeze_steps=80",
        "env.max_episode_steps=35",
        "selector.baseline=value",
        "selector.segment_return=rule_reward",  # the rule's reward, from all prompts' scores
        "run.total_steps=160",
    ]
    for mode in ("false", "true"):
        cfg, _ = stage2_config(
            "stage2",
            worker,
            [*common, f"vlm.overlap={mode}", f"run.out_dir={tmp_path / mode}", "run.name=s2"],
        )
        run_training(cfg, argv=["t"])
    a, b = tmp_path / "false" / "s2", tmp_path / "true" / "s2"
    _same_runs(a, b)
    sa, sb = (
        ck.read_tree(ck.latest_checkpoint(a), "stage2"),
        ck.read_tree(ck.latest_checkpoint(b), "stage2"),
    )
    _assert_tree_equal(sa["learner"], sb["learner"])
    assert [r["segment_return_mean"] for r in _metrics(a)] == [
        r["segment_return_mean"] for r in _metrics(b)
    ]


class _StopAt(BaseCallback):
    """Asks the trainer to stop at env step ``at`` (mid-rollout), like a SIGTERM would."""

    def __init__(self, trainer, at):
        super().__init__()
        self.trainer, self.at = trainer, at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            self.trainer.request_stop()
        return True


def test_a_stop_mid_rollout_with_scores_in_flight_loses_nothing(tmp_path, monkeypatch):
    """Stopped at env step 60 of an 80-step rollout (scores pending), the overlapped run's
    checkpoint holds exactly the synchronous run's state; both resumed, they train the same."""
    common = [
        *SIMULATED,
        "env.vec_env=subproc",
        "env.max_episode_steps=30",
        "run.checkpoint_every=0",
        "eval.every_steps=0",
        "ppo.lr_schedule=constant",
    ]
    monkeypatch.setattr(Stage1Trainer, "stage_callbacks", lambda self: [_StopAt(self, 60)])
    for mode in ("false", "true"):
        summary = run_training(tiny("smoke", tmp_path / mode, *common, f"vlm.overlap={mode}"))
        assert summary["interrupted"] and summary["env_steps"] == 60
    a, b = tmp_path / "false" / "run", tmp_path / "true" / "run"
    _same_runs(a, b)
    monkeypatch.setattr(Stage1Trainer, "stage_callbacks", lambda self: [])
    for run in (a, b):
        _set_budget(run, 140)
        run_training(resume_dir=run)
    _same_runs(a, b)
