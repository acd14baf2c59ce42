"""Stage 2 end to end with tiny budgets: CLI, freeze, resume, evaluation seam, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rmtl.cli import main as cli_main
from rmtl.phases.rule import RuleSelector
from rmtl.run import checkpoint as ck
from rmtl.train.run import run_training
from rmtl.train.stage2 import stage2_config
from tests.fakes import LIFT
from tests.train.test_train import _resume, _set_budget, rows, tiny

S2 = [
    "selector.bc_episodes=4",
    "selector.bc_updates=30",
    "selector.bc_min_segments=8",
    "run.progress=false",
    "run.tensorboard=false",
    "eval.every_steps=0",
    "eval.n_envs=2",
    "eval.episodes=2",
    "run.checkpoint_every=0",
]


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("worker")
    run_training(tiny("oracle", tmp, "eval.every_steps=0"), argv=["test"])
    return tmp / "run"


def s2(worker, out: Path, *extra, name="s2"):
    cfg, _ = stage2_config(
        "stage2", worker, [*S2, f"run.out_dir={out}", f"run.name={name}", *extra]
    )
    return cfg


def test_stage2_through_the_cli(worker, tmp_path, capsys):
    sets = [*S2, f"run.out_dir={tmp_path}", "run.name=m", "run.total_steps=160"]
    sets += ["eval.every_steps=80", "stage2.freeze_steps=80"]
    rc = cli_main(
        ["train", "stage2", "--worker", str(worker), *sum((["--set", s] for s in sets), [])]
    )
    assert rc == 0
    run = tmp_path / "m"
    cfg_text = (run / "config.yaml").read_text()
    assert "kind: manager" in cfg_text and "stage2/oracle" in cfg_text  # picked for the worker
    bc = json.loads((run / "stage2_bc.json").read_text())
    assert bc["decision_states"] >= 8 and 0.0 <= bc["accuracy"] <= 1.0
    m = rows(run / "metrics.jsonl")
    for key in (
        "manager_entropy",
        "manager_agreement",
        "manager_later_when_far",
        "manager_later_than_rule",
        "segment_return_mean",
    ):
        assert key in m[-1], key
    for r in m:  # later than the rule and equal to it are disjoint shares of the decisions
        assert 0.0 <= r["manager_later_than_rule"] <= 1.0 - r["manager_agreement"] + 1e-12
    assert [r["worker_frozen"] for r in m] == [1, 0]  # the update at 80 frozen, at 160 not
    ev = rows(run / "eval.jsonl")
    assert ev and ev[-1]["selector"] == "ManagerSelector" and ev[-1]["agreement"] is not None
    ckpt = ck.latest_checkpoint(run)
    assert ck.read_tree(ckpt, "selector") is not None and ck.read_tree(ckpt, "stage2") is not None
    # rmtl eval: the run's manager by default, the rule on request
    assert cli_main(["eval", str(run), "--episodes", "2", "--n-envs", "2"]) == 0
    assert "agreement with the rule" in capsys.readouterr().out
    assert (
        cli_main(["eval", str(run), "--episodes", "2", "--n-envs", "2", "--selector", "rule"]) == 0
    )


def _actor_critic(model):
    p = model.policy
    actor = [*p.mlp_extractor.policy_net.parameters(), *p.action_net.parameters(), p.log_std]
    critic = [*p.mlp_extractor.value_net.parameters(), *p.value_net.parameters()]
    return [a.detach().clone() for a in actor], [c.detach().clone() for c in critic]


def test_the_freeze_freezes_the_actor_and_unfreezes_at_its_step(worker, tmp_path):
    from rmtl.train.stage2 import Stage2Trainer

    w_actor, w_critic = _actor_critic(ck.load_checkpoint_for_eval(worker)[1])
    cfg = s2(worker, tmp_path, "run.total_steps=160", "stage2.freeze_steps=80")
    cfg_dir = tmp_path / "s2"
    cfg_dir.mkdir()
    t = Stage2Trainer(cfg, cfg_dir)
    t.setup()
    try:
        assert t.frozen and t.model.lr_schedule(1.0) == cfg.ppo.learning_rate
        t.cfg.run.total_steps = 80  # one rollout (2 envs x 40 steps): inside the freeze
        t.train()
        actor, critic = _actor_critic(t.model)
        for a, b in zip(actor, w_actor):
            torch.testing.assert_close(a, b, rtol=0, atol=0)  # bitwise equal
        assert any(not torch.equal(a, b) for a, b in zip(critic, w_critic))  # the critic trained
        assert t.frozen  # the update on the first 80 steps was inside the freeze
        t.cfg.run.total_steps = 160
        t.train()
        assert not t.frozen
        assert all(g["lr"] == pytest.approx(1e-4) for g in t.model.policy.optimizer.param_groups)
        actor2, _ = _actor_critic(t.model)
        assert any(not torch.equal(a, b) for a, b in zip(actor2, w_actor))
    finally:
        t.close()


def test_worker_drift_is_zero_in_the_freeze_then_grows_and_matches_a_hand_computed_kl(
    worker, tmp_path
):
    import math

    from rmtl.train.stage2 import Stage2Trainer

    cfg = s2(worker, tmp_path, "run.total_steps=240", "stage2.freeze_steps=80")
    run_training(cfg, argv=["test"])
    r = rows(tmp_path / "s2" / "metrics.jsonl")
    kl = [x["worker_kl_to_stage1_on_rule"] for x in r]
    # rollouts end at 80, 160, 240; the first update past the freeze follows the 160 rollout
    assert kl[:2] == [0.0, 0.0] and kl[2] > 0
    assert all(x["worker_kl_to_stage1_off_rule"] in (None, 0.0) for x in r[:2])

    # KL(N(mu, s) || N(mu, 2 s)) = log 2 + 1/8 - 1/2 per action dimension
    cfg = s2(worker, tmp_path / "b", "run.total_steps=80", "stage2.freeze_steps=80")
    (tmp_path / "b" / "s2").mkdir(parents=True)
    t = Stage2Trainer(cfg, tmp_path / "b" / "s2")
    t.setup()
    try:
        t.train()
        with torch.no_grad():
            t.reference.log_std += math.log(2.0)
        buf = t.model.rollout_buffer
        on = np.zeros((buf.buffer_size, buf.n_envs), dtype=bool)
        on[:, 0] = True
        d = t.worker_drift(on)
        n_act = t.model.action_space.shape[0]
        want = n_act * (math.log(2.0) + 1 / 8 - 1 / 2)
        assert d["worker_kl_to_stage1_on_rule"] == pytest.approx(want, rel=1e-5)
        assert d["worker_kl_to_stage1_off_rule"] == pytest.approx(want, rel=1e-5)
        assert (
            t.worker_drift(np.ones((buf.buffer_size, buf.n_envs), bool))[
                "worker_kl_to_stage1_off_rule"
            ]
            is None
        )
    finally:
        t.close()


def test_default_freeze_and_rates_are_the_papers():
    from rmtl.config.load import load_config

    cfg = load_config("paper/stage2_rmtl")
    assert cfg.stage2.freeze_steps == 50_000 and cfg.stage2.finetune_lr == 1e-4
    sel = cfg.selector
    assert (sel.hold, sel.epsilon, sel.entropy_coef, sel.kl_coef) == (3, 0.2, 0.01, 0.30)
    assert sel.hidden == (128, 128) and sel.bc_episodes == 250 and sel.bc_updates == 3500


def test_linear_finetune_schedule_falls_from_finetune_lr_at_the_freeze_to_zero_at_the_end():
    from types import SimpleNamespace

    from rmtl.config.schema import Stage2Config
    from rmtl.train.stage2 import Stage2Trainer

    def lr(n, frozen=False, schedule="linear"):
        cfg = SimpleNamespace(
            ppo=SimpleNamespace(learning_rate=3e-4),
            run=SimpleNamespace(total_steps=200_000),
            stage2=Stage2Config(freeze_steps=50_000, finetune_schedule=schedule),
        )
        fake = SimpleNamespace(cfg=cfg, frozen=frozen, model=SimpleNamespace(num_timesteps=n))
        return Stage2Trainer._learning_rate(fake, 1.0)

    # 1e-4 * (200k - n) / 150k
    assert lr(50_000) == pytest.approx(1e-4)
    assert lr(125_000) == pytest.approx(5e-5)
    assert lr(170_000) == pytest.approx(2e-5)
    assert lr(200_000) == 0.0 and lr(210_000) == 0.0  # never negative
    assert lr(40_000) == pytest.approx(1e-4)  # before the freeze's end: capped at finetune_lr
    assert lr(125_000, frozen=True) == 3e-4  # frozen: the critic at ppo.learning_rate
    assert lr(125_000, schedule="constant") == 1e-4  # the paper's
    assert Stage2Config().finetune_schedule == "constant"


def test_a_staircase_reward_under_the_papers_return_warns_of_the_hazard(worker, tmp_path, capsys):
    from rmtl.config.load import load_config
    from rmtl.train.stage2 import choice_dependent_reward

    # (a Stage-2 run's reward is its worker's: set here as a worker's run would)
    assert "oracle" in choice_dependent_reward(load_config("stage2/oracle", ["reward.mode=oracle"]))
    calibrated = load_config("stage2/surrogate", ["shaping.mode=calibrated"])
    assert choice_dependent_reward(calibrated) is None
    assert choice_dependent_reward(load_config("stage2/oracle", ["reward.mode=dense"])) is None
    banded = load_config("stage2/surrogate", ["shaping.mode=banded"])
    assert choice_dependent_reward(banded) == "shaping.mode=banded"
    single = load_config("stage2/surrogate", ["shaping.mode=banded", "scorer.mode=single_prompt"])
    assert choice_dependent_reward(single) is None  # one prompt, one band
    for ret, warned in (("reward", True), ("rule_reward", False)):  # the worker is an oracle run
        cfg = s2(worker, tmp_path / ret, "run.total_steps=80", f"selector.segment_return={ret}")
        run_training(cfg, argv=["test"])
        err = capsys.readouterr().err
        assert ("pays a later micro-task more" in err) is warned, ret


def test_stage2_over_a_staircase_worker_defaults_to_the_choice_invariant_return(
    worker, tmp_path, capsys
):
    """The worker (an oracle run) pays later micro-tasks more: the return and baseline that
    neutralise the hazard are the default, said in one line; each stays one --set away."""
    cfg, _ = stage2_config("stage2", worker, [])
    assert (cfg.selector.segment_return, cfg.selector.baseline) == ("rule_reward", "value")
    run_training(s2(worker, tmp_path, "run.total_steps=80"), argv=["test"])
    err = capsys.readouterr().err
    assert "Stage 2 uses selector.segment_return=rule_reward with selector.baseline=value" in err
    cfg, _ = stage2_config("paper/stage2_rmtl", worker, ["selector.segment_return=reward"])
    assert (cfg.selector.segment_return, cfg.selector.baseline) == ("reward", "value")
    paper = ["selector.segment_return=reward", "selector.baseline=none"]
    cfg, _ = stage2_config("paper/stage2_rmtl", worker, paper)
    assert (cfg.selector.segment_return, cfg.selector.baseline) == ("reward", "none")
    assert "Stage 2 uses" not in capsys.readouterr().err


def test_value_baseline_on_the_choice_dependent_return_warns(worker, tmp_path, capsys):
    for ret, warned in (("reward", True), ("rule_reward", False)):
        cfg = s2(
            worker,
            tmp_path / ret,
            "run.total_steps=80",
            "selector.baseline=value",
            f"selector.segment_return={ret}",
        )
        run_training(cfg, argv=["test"])
        err = capsys.readouterr().err
        assert ("warning: selector.baseline=value with" in err) is warned, ret


def _same_final_state(ca, cb) -> int:
    """Two Stage-2 checkpoints hold the same worker, manager and manager RNG; their env step."""
    ma, mb = ck.load_checkpoint_for_eval(ca)[1], ck.load_checkpoint_for_eval(cb)[1]
    assert ma.num_timesteps == mb.num_timesteps
    for pa, pb in zip(ma.policy.parameters(), mb.policy.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    sa, sb = ck.read_tree(ca, "selector"), ck.read_tree(cb, "selector")
    for k in sa["net"]:
        np.testing.assert_array_equal(np.asarray(sa["net"][k]), np.asarray(sb["net"][k]))
    assert sa["rng"] == sb["rng"]
    return int(ma.num_timesteps)


@pytest.mark.parametrize("baseline", ["none", "value"])
def test_stage2_resume_is_the_same_as_running_straight_through(worker, tmp_path, baseline):
    common = ["stage2.freeze_steps=80", "env.max_episode_steps=35", f"selector.baseline={baseline}"]
    a = s2(worker, tmp_path / "a", *common, "run.total_steps=240")
    run_training(a, argv=["test"])
    b = s2(worker, tmp_path / "b", *common, "run.total_steps=160")
    run_training(b, argv=["test"])
    _set_budget(tmp_path / "b" / "s2", 240)
    run_training(resume_dir=tmp_path / "b" / "s2")
    ca = ck.latest_checkpoint(tmp_path / "a" / "s2")
    cb = ck.latest_checkpoint(tmp_path / "b" / "s2")
    assert _same_final_state(ca, cb) == 240
    ra, rb = (
        rows(tmp_path / "a" / "s2" / "metrics.jsonl"),
        rows(tmp_path / "b" / "s2" / "metrics.jsonl"),
    )
    keys = ["reward_mean", "manager_entropy", "manager_agreement", "segment_return_mean"]
    keys += ["worker_kl_to_stage1_on_rule", "worker_kl_to_stage1_off_rule"]
    assert ra[-1]["worker_kl_to_stage1_on_rule"] > 0  # fine-tuned past the freeze
    if baseline == "value":
        keys += ["manager_baseline_mse", "manager_baseline_explained_variance"]
        assert all(r["manager_baseline_mse"] is not None for r in ra)
        la = ck.read_tree(ca, "stage2")["learner"]["baseline"]["net"]
        lb = ck.read_tree(cb, "stage2")["learner"]["baseline"]["net"]
        for k in la:
            np.testing.assert_array_equal(np.asarray(la[k]), np.asarray(lb[k]))
    for key in keys:
        assert [r[key] for r in ra] == [r[key] for r in rb], key


class SpySelector(RuleSelector):
    """The rule, recording every batch it is asked about."""

    def __init__(self):
        super().__init__(LIFT)
        self.batches: list[int] = []
        self.choices: list[np.ndarray] = []

    def select(self, states, episode_start):
        self.batches.append(len(states))
        out = super().select(states, episode_start)
        self.choices.append(out)
        return out


def test_evaluation_chooses_on_the_training_seam_with_a_fixed_batch(worker):
    from rmtl.eval.evaluate import evaluate
    from rmtl.phases.vec_phase import VecPhaseWrapper
    from rmtl.run.build import build_env_stack, make_term

    cfg, model, obs_rms, _ = ck.load_checkpoint_for_eval(worker)
    spy = SpySelector()
    res, _ = evaluate(
        model, cfg, obs_rms, episodes=5, seed=0, difficulty=1.0, n_envs=2, selector=spy
    )
    assert res.episodes == 5
    assert set(spy.batches) == {2}  # never a shrinking batch: a stateful selector stays keyed
    # the training stack chooses through the same wrapper class
    stack = build_env_stack(cfg, 1, 0, make_term(cfg), 16, vec_kind="dummy")
    try:
        assert type(stack.reward.phaser) is VecPhaseWrapper
    finally:
        stack.venv.close()


def test_eval_choices_match_the_selector_on_the_states_it_saw(worker):
    """Every micro-task the evaluation acted under is the selector's answer for that state."""
    from rmtl.eval.evaluate import eval_stack

    cfg, model, obs_rms, _ = ck.load_checkpoint_for_eval(worker)
    venv, phaser = eval_stack(cfg, RuleSelector(LIFT), obs_rms, 10.0, 0, 4, 1.0, 2, 0)
    try:
        obs = venv.reset()
        for _ in range(50):
            raw = phaser.venv.buf_obs["observation"].copy()
            want = RuleSelector(LIFT).select(raw, np.zeros(2, bool))
            actions, _ = model.predict(obs, deterministic=True)
            obs, _, _, infos = venv.step(actions)
            assert [i["rmtl/phase"] for i in infos] == want.tolist()
    finally:
        venv.close()


def test_bad_workers_are_one_line_errors(worker, tmp_path, capsys):
    import shutil

    # a worker without the phase one-hot, a corrupt checkpoint, nothing at all
    plain = tmp_path / "plain"
    run_training(tiny("oracle", plain, "eval.every_steps=0", "env.phases=false"), argv=["test"])
    broken = tmp_path / "broken"
    shutil.copytree(worker, broken)
    for c in ck.list_checkpoints(broken):
        (c / "policy.pt").write_bytes(b"garbage")
    cases = [
        (tmp_path / "nothing", "no such run"),
        (plain / "run", "phase one-hot"),
        (ck.list_checkpoints(broken)[-1], "checkpoint"),
    ]
    capsys.readouterr()
    for target, msg in cases:
        rc = cli_main(
            ["train", "stage2", "--worker", str(target), "--set", f"run.out_dir={tmp_path}"]
        )
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and msg in err[0], (target, err)


def test_a_worker_whose_policy_does_not_fit_is_refused(worker, tmp_path, capsys):
    other = tmp_path / "other"
    run_training(tiny("oracle", other, "eval.every_steps=0", "ppo.net_arch=[16,16]"), argv=["test"])
    capsys.readouterr()
    sets = [*S2, f"run.out_dir={tmp_path}", "ppo.net_arch=[32,32]", "run.total_steps=80"]
    rc = cli_main(
        ["train", "stage2", "--worker", str(other / "run"), *sum((["--set", s] for s in sets), [])]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "does not fit" in err[0], err


def test_compare_refuses_runs_of_different_tasks(worker, tmp_path, capsys):
    other = tmp_path / "other"
    run_training(
        tiny("oracle", other, "eval.every_steps=0", "env.max_episode_steps=30"), argv=["test"]
    )
    capsys.readouterr()
    rc = cli_main(
        [
            "compare",
            str(worker),
            str(other / "run"),
            "--episodes",
            "2",
            "--out",
            str(tmp_path / "c"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "different tasks" in err[0], err
    assert cli_main(["compare", f"{worker}@boss", "--out", str(tmp_path / "c")]) == 2
    no_step = ["compare", f"{worker}@300", "--episodes", "2", "--out", str(tmp_path / "c")]
    assert cli_main(no_step) == 2  # no checkpoint at (or one rollout after) step 300
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "rule, manager or a step count" in err[0] and "step" in err[1]


def test_compare_writes_the_table(worker, tmp_path, capsys):
    rc = cli_main(
        [
            "compare",
            str(worker),
            f"{worker}@rule",
            f"{worker}@80@rule",  # the checkpoint at env step 80, under the rule
            "--episodes",
            "3",
            "--n-envs",
            "2",
            "--out",
            str(tmp_path / "c"),
        ]
    )
    assert rc == 0
    rows_ = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert len(rows_) == 3 and rows_[0]["success_rate"] == rows_[1]["success_rate"]  # same seeds
    assert rows_[0]["checkpoint"].endswith("step_000000160")
    assert rows_[2]["checkpoint"].endswith("step_000000080")
    assert (tmp_path / "c" / "compare.png").stat().st_size > 0
    assert "PRIVILEGED" in (tmp_path / "c" / "compare.md").read_text()


@pytest.fixture(scope="module")
def pick_place_worker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pp-worker")
    run_training(tiny("pick_place/oracle", tmp, "eval.every_steps=0"), argv=["test"])
    return tmp / "run"


def test_stage2_on_pick_place_has_a_four_way_manager_over_the_goal_state(
    pick_place_worker, tmp_path
):
    cfg = s2(pick_place_worker, tmp_path, "run.total_steps=160")
    assert cfg.task == "fetch_pick_place" and cfg.preset == "stage2/pick_place/oracle"
    assert tuple(cfg.selector.bins) == (0.04, 0.15, 0.02, 0.06)
    run_training(cfg, argv=["test"])
    m = rows(tmp_path / "s2" / "metrics.jsonl")
    assert "share_transport" in m[-1] and m[-1]["manager_segments"] > 0
    sel = ck.read_tree(ck.latest_checkpoint(tmp_path / "s2"), "selector")
    assert np.asarray(sel["obs_mean"]).shape == (28,)  # observation + goal, normalised


def test_a_worker_of_another_task_and_rows_of_different_tasks_are_one_line(
    worker, pick_place_worker, tmp_path, capsys
):
    capsys.readouterr()
    rc = cli_main(
        [
            "train",
            "stage2/oracle",
            "--worker",
            str(pick_place_worker),
            "--set",
            f"run.out_dir={tmp_path}",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "a fetch_pick_place worker" in err[0] and "for task fetch_lift" in err[0]
    rc = cli_main(
        ["compare", str(worker), str(pick_place_worker), "--episodes", "2", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "different tasks" in err[0], err


def test_worker_at_step_picks_that_checkpoint(worker, tmp_path, capsys):
    cfg, ckpt = stage2_config("stage2", f"{worker}@80", [*S2, f"run.out_dir={tmp_path}"])
    assert ckpt.name == "step_000000080" and cfg.stage2.worker.endswith("step_000000080")
    _, newest = stage2_config("stage2", str(worker), [*S2, f"run.out_dir={tmp_path}"])
    assert newest.name == "step_000000160"
    # a periodic checkpoint lands at the first rollout boundary past its step: @0.1k -> 160
    _, near = stage2_config("stage2", f"{worker}@0.1k", [*S2, f"run.out_dir={tmp_path}"])
    assert near.name == "step_000000160"
    for at, msg in [("999", "checkpoints there: 80, 160"), ("soon", "not a step count")]:
        rc = cli_main(["train", "stage2", "--worker", f"{worker}@{at}"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and msg in err[0], err


def test_compare_sweep_evaluates_the_three_policies_of_each_stage2_trial(worker, tmp_path, capsys):
    """A sweep directory around one real Stage-2 trial: `rmtl compare --sweep` evaluates the
    manager, the same worker under the rule and the Stage-1 worker under the rule on the same
    paired seeds, keeps the per-episode outcomes, and reuses its files on a rerun."""
    from rmtl.sweep.run import write_state
    from rmtl.sweep.spec import Resources, Trial

    sweep = tmp_path / "sw"
    sets = [*S2, f"run.out_dir={sweep / 'trials'}", "run.name=m-seed0", "run.total_steps=160"]
    sets += ["stage2.freeze_steps=80"]
    args = ["train", "stage2", "--worker", str(worker), *sum((["--set", s] for s in sets), [])]
    assert cli_main(args) == 0
    (sweep / "sweep.yaml").write_text("name: sw\n")
    trial = Trial(
        name="m-seed0", group="m", seed=0, preset="stage2", overrides=[],
        resources=Resources(), worker=str(worker),
    )  # fmt: skip
    (sweep / "trials.json").write_text(json.dumps([trial.model_dump(mode="json")]))
    write_state(sweep, "m-seed0", {"status": "done", "attempts": []})
    out = tmp_path / "cmp"
    cmd = ["compare", "--sweep", str(sweep), "--episodes", "4", "--n-envs", "2", "--out", str(out)]
    capsys.readouterr()
    assert cli_main(cmd) == 0
    text = capsys.readouterr().out
    assert "| m (PRIVILEGED) | 1 |" in text
    rows_ = json.loads((out / "trials" / "m-seed0.json").read_text())
    assert [r["label"].split(" (")[0] for r in rows_] == ["learned manager", "rule selector"]
    (wfile,) = (out / "workers").iterdir()
    (w,) = json.loads(wfile.read_text())
    assert w["checkpoint"] == str(ck.latest_checkpoint(worker))
    for r in [*rows_, w]:
        assert len(r["episode_success"]) == 4
        assert r["episode_success"].count("1") / 4 == r["success_rate"]
    (rec,) = json.loads((out / "stage2_seeds.json").read_text())["trials"]
    assert rec["worker"] == w["checkpoint"] and rec["manager_later_when_far"] is not None
    mtime = wfile.stat().st_mtime_ns
    assert cli_main(cmd) == 0  # the files are reused
    assert wfile.stat().st_mtime_ns == mtime
    capsys.readouterr()
    assert cli_main([*cmd, str(worker)]) == 2
    assert "give no RUNs" in capsys.readouterr().err
    assert cli_main(["compare", "--sweep", str(tmp_path), "--out", str(out)]) == 2
    assert "not a sweep directory" in capsys.readouterr().err
    assert cli_main(["compare", "--out", str(out)]) == 2


def _children(pid: int) -> list[int]:
    """Every descendant process of ``pid`` (read from /proc)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        out += [int(k) for k in kids]
        todo += [int(k) for k in kids]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_a_signal_to_the_whole_group_during_the_bc_warm_start_saves_and_resumes(
    worker, tmp_path, sig
):
    """A signal to every process of the job in the BC warm start: a checkpoint at env step 0,
    exit 130, no traceback, no env worker left behind, and --resume redoes the warm start and
    trains on. (Before: the learner died at once, the env workers, which ignore the signal, were
    orphaned, and the folder stayed without a checkpoint.)"""
    import os
    import signal
    import subprocess
    import sys
    import time

    over = [
        *S2,
        "selector.bc_episodes=100000",  # the warm start outlasts the signal
        "env.vec_env=subproc",
        "run.total_steps=80",
        f"run.out_dir={tmp_path}",
        "run.name=s2",
    ]
    cmd = [sys.executable, "-m", "rmtl.cli", "train", "stage2", "--worker", str(worker)]
    cmd += sum((["--set", o] for o in over), [])
    errfile = tmp_path / "stderr.txt"
    with open(errfile, "w") as errf:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=errf, text=True, start_new_session=True
        )
    deadline = time.monotonic() + 300
    # the warm start says when it starts collecting (it would for hours): signal inside it, on
    # a loaded machine too (a fixed wait after the env workers came up was not always enough)
    marker = "BC warm start: collecting"
    while marker not in errfile.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, errfile.read_text()[-2000:]
        time.sleep(0.2)
    assert marker in errfile.read_text()
    time.sleep(2.0)
    os.killpg(proc.pid, getattr(signal, sig))
    out, _ = proc.communicate(timeout=120)
    err = errfile.read_text()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert f"{sig} received; saving a checkpoint" in err and "stopped in the BC warm start" in err
    assert "interrupted at 0 env steps" in out or "interrupted at" in out, out
    run = tmp_path / "s2"
    ckpt = ck.latest_checkpoint(run)
    assert ck.read_state(ckpt)["env_steps"] == 0 and ck.read_tree(ckpt, "stage2")["bc"] is None
    left = []
    for _ in range(50):  # nothing of the job is left running
        left = [
            q.name
            for q in Path("/proc").iterdir()
            if q.name.isdigit() and _pgid(int(q.name)) == proc.pid
        ]
        if not left:
            break
        time.sleep(0.2)
    assert not left, [Path(f"/proc/{q}/cmdline").read_bytes()[:200] for q in left]
    # resume with a warm start that ends: it is redone, then training runs to the budget
    res = _resume(run, edit=lambda cfg: cfg["selector"].update(bc_episodes=4))
    assert "BC warm start on" in res.stderr
    assert ck.read_state(ck.latest_checkpoint(run))["env_steps"] >= 80


def test_a_warm_start_stopped_and_resumed_is_the_same_as_running_straight_through(
    worker, tmp_path, monkeypatch
):
    """The step-0 checkpoint of a stopped warm start holds the RNG of its first step: --resume
    redoes it exactly, and the run ends with the same manager and worker weights."""
    from rmtl.train import stage2 as s2mod

    extra = ["run.total_steps=160", "selector.bc_episodes=4"]
    straight = run_training(s2(worker, tmp_path / "a", *extra, name="s2"), argv=["test"])
    assert not straight["interrupted"]

    real = s2mod.Stage2Trainer.warm_start
    calls = {"n": 0}

    def stop_midway(self):
        calls["n"] += 1
        if calls["n"] == 1:  # the first (fresh) warm start is stopped after its first steps
            import rmtl.eval.evaluate as ev

            real_stack = ev.eval_stack

            def stack(*a, **k):
                venv, phaser = real_stack(*a, **k)
                step = venv.step
                count = {"n": 0}

                def stepping(actions):
                    count["n"] += 1
                    if count["n"] == 3:
                        self.request_stop()
                    return step(actions)

                venv.step = stepping
                return venv, phaser

            monkeypatch.setattr(ev, "eval_stack", stack)
            try:
                return real(self)
            finally:
                monkeypatch.setattr(ev, "eval_stack", real_stack)
        return real(self)

    monkeypatch.setattr(s2mod.Stage2Trainer, "warm_start", stop_midway)
    stopped = run_training(s2(worker, tmp_path / "b", *extra, name="s2"), argv=["test"])
    assert stopped["interrupted"] and stopped["env_steps"] == 0
    resumed = run_training(resume_dir=tmp_path / "b" / "s2")
    assert resumed["env_steps"] == straight["env_steps"]
    ca, cb = (
        ck.latest_checkpoint(tmp_path / "a" / "s2"),
        ck.latest_checkpoint(tmp_path / "b" / "s2"),
    )
    assert _same_final_state(ca, cb) == straight["env_steps"]
    ba, bb = ck.read_tree(ca, "stage2")["bc"], ck.read_tree(cb, "stage2")["bc"]
    np.testing.assert_array_equal(np.asarray(ba["labels"]), np.asarray(bb["labels"]))
    assert ba["accuracy"] == bb["accuracy"]
    ra = rows(tmp_path / "a" / "s2" / "metrics.jsonl")
    rb = rows(tmp_path / "b" / "s2" / "metrics.jsonl")
    assert [r["reward_mean"] for r in ra] == [r["reward_mean"] for r in rb]


def _pgid(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[2])
    except (OSError, IndexError, ValueError):
        return None
