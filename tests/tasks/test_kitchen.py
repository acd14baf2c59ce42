"""``franka_kitchen``: a task of another robot through the task seam (its env class named by the
spec), checked against Gymnasium-Robotics' own kitchen facts and completions."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from rmtl.cli import main as cli_main
from rmtl.config.load import load_config
from rmtl.envs.make import make_env
from rmtl.errors import RmtlError
from rmtl.tasks import franka_kitchen as fk
from rmtl.tasks import get_task
from tests.train.test_offpolicy import TINY_OFF


@pytest.fixture(scope="module")
def kitchen():
    return get_task("franka_kitchen")


@pytest.fixture()
def env(kitchen):
    e = make_env(kitchen, seed=0)
    yield e
    e.close()


def test_the_tasks_facts_are_the_envs_own(env):
    from gymnasium_robotics.envs.franka_kitchen import kitchen_env as ke

    assert fk.COMPLETE_DISTANCE == ke.BONUS_THRESH
    for name in fk.SUBTASKS:
        assert fk.QPOS[name] == tuple(ke.OBS_ELEMENT_INDICES[name])
        assert np.array_equal(fk.GOALS[name], ke.OBS_ELEMENT_GOALS[name])
    init = env._base.robot_env.init_qpos
    for i, v in fk.STOCK_QPOS.items():
        assert init[i] == pytest.approx(v, abs=1e-12)
    for name, site in fk.HANDLES.items():
        assert env.model.site(site).name == site, name


def test_the_task_state_reads_the_simulations_joints_and_sites(env, kitchen):
    obs, _ = env.reset(options={"difficulty": 1.0})
    s = kitchen.state_of(obs)[None]
    assert s.shape == (1, kitchen.state_dim)
    for name in fk.SUBTASKS:  # the env's observation noise is 5e-4 x its amplitude at most
        got = fk.element(s, name)[0]
        assert np.allclose(got, env.data.qpos[list(fk.QPOS[name])], atol=1e-2), name
    assert np.allclose(s[0, fk.SLICES["end_effector"]], env.data.site("end_effector").xpos)


def test_curriculum_starts_complete_the_chains_first_subtasks(env, kitchen):
    for d, n_done in ((0.0, 3), (0.2, 3), (0.3, 2), (0.6, 1), (0.8, 0), (1.0, 0)):
        obs, _ = env.reset(options={"difficulty": d})
        assert obs["completed"].tolist() == [1.0] * n_done + [0.0] * (4 - n_done), d
        assert sorted(env._base.episode_task_completions) == sorted(fk.SUBTASKS[:n_done])
        assert kitchen.rule(kitchen.state_of(obs)[None], ())[0] == min(n_done, 3)
    for stage in kitchen.curriculum:  # each stage's range gives one number of subtasks done
        ns = {min(int(np.floor((1 - d) * 4)), 3) for d in (stage.d_min, stage.d_max)}
        assert len(ns) == 1, stage


def test_completions_and_success_are_the_envs_own(env, kitchen):
    """A random rollout's ``completed`` entry follows the env's step_task_completions; with the
    last subtask's joint put at its goal the next step succeeds, terminates and pays the bonus."""
    env.reset(options={"difficulty": 0.0})
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 9))
        done = sorted(n for n, c in zip(fk.SUBTASKS, obs["completed"]) if c)
        assert done == sorted(env._base.episode_task_completions)
        assert r == 0.0 and not term
    env.data.qpos[19] = fk.GOALS["slide cabinet"][0]
    obs, r, term, trunc, info = env.step(np.zeros(9))
    assert obs["completed"].tolist() == [1.0] * 4
    assert info["rmtl/success"] and term and r == 1.0 and info["rmtl/subtasks_completed"] == 4.0


def test_get_set_state_continues_bit_identically(env):
    env.reset(options={"difficulty": 0.6})
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 9))
    state = env.get_state()
    acts = [rng.uniform(-1, 1, 9) for _ in range(8)]
    first = [env.step(a) for a in acts]
    env.reset(options={"difficulty": 1.0})  # somewhere else entirely
    got = env.set_state(state)
    assert all(np.array_equal(got[k], state["obs"][k]) for k in got)
    again = [env.step(a) for a in acts]
    for (o1, r1, *_), (o2, r2, *_) in zip(first, again):
        assert r1 == r2 and all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_progress_by_hand(kitchen):
    s = np.zeros((2, fk.STATE_DIM))
    for i, v in fk.STOCK_QPOS.items():
        s[:, fk.OBS_OFFSET + i] = v
    s[:, fk.SLICES["handles"]] = 1.0  # every handle at (1, 1, 1)
    s[0, fk.SLICES["end_effector"]] = 1.0  # state 0: the hand on every handle
    s[1, fk.SLICES["end_effector"]] = (1.0, 1.0, 1.0 + 0.4)  # state 1: 0.4 m away
    s[1, fk.SLICES["completed"]] = (1, 0, 0, 0)
    p = kitchen.progress(type("Step", (), {"states": s})())
    assert np.allclose(p[0], 0.5)  # joints at the start (0), reach 1
    assert p[1, 0] == 1.0 and np.allclose(p[1, 1:], 0.5 * (1 - 0.4 / fk.REACH_SCALE))
    s[0, fk.OBS_OFFSET + 22] = -0.30  # the microwave 0.45 from its goal: 2/3 of its way
    p = kitchen.progress(type("Step", (), {"states": s})())
    way = (fk.START_DISTANCE["microwave"] - 0.45) / (fk.START_DISTANCE["microwave"] - 0.3)
    assert way == pytest.approx(0.667, abs=0.01)
    assert p[0, 0] == pytest.approx(0.5 + 0.5 * way)


def test_kitchen_trains_resumes_evaluates_and_compares(tmp_path, capsys):
    """SAC over the PRIVILEGED oracle, tiny: a run, its --resume to a longer budget, rmtl eval and
    rmtl compare -- nothing outside the task module, its presets and its env class."""
    over = [*TINY_OFF, "run.total_steps=80", "run.checkpoint_every=40", "run.threads=1"]
    args = ["train", "kitchen/oracle", *sum((["--set", o] for o in over), [])]
    args += ["--set", f"run.out_dir={tmp_path}", "--set", "run.name=run"]
    assert cli_main(args) == 0
    run = tmp_path / "run"
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["task"] == "franka_kitchen"
    cfg["run"]["total_steps"] = 120
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert cli_main(["train", "--resume", str(run)]) == 0
    capsys.readouterr()
    assert cli_main(["eval", str(run), "--episodes", "2", "--difficulty", "0"]) == 0
    out = capsys.readouterr().out
    assert "slide_cabinet" in out and "PRIVILEGED" in out
    assert cli_main(["compare", str(run), "--episodes", "2", "--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "c" / "compare.json").is_file()


def test_kitchen_presets_load_and_refuse_thresholds(capsys):
    for p in ("kitchen/oracle", "kitchen/surrogate", "kitchen/zero_signal"):
        cfg = load_config(p)
        assert cfg.task == "franka_kitchen" and cfg.privileged
        assert tuple(cfg.selector.bins) == ()
    assert load_config("kitchen/zero_signal").vlm.surrogate.signal == 0.0
    code = cli_main(["train", "kitchen/oracle", "--set", "selector.bins=[0.04,0.15]"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no thresholds" in err[0]


def test_a_fetch_run_resumed_under_the_kitchen_is_one_line(tmp_path, capsys):
    over = [*TINY_OFF, "run.total_steps=40", "run.checkpoint_every=40", "run.threads=1"]
    args = ["train", "sac/oracle", *sum((["--set", o] for o in over), [])]
    assert cli_main([*args, "--set", f"run.out_dir={tmp_path}", "--set", "run.name=run"]) == 0
    run = tmp_path / "run"
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["task"], cfg["run"]["total_steps"] = "franka_kitchen", 80
    # what the task fills (views, prompts, rule thresholds, stages) left to the kitchen's defaults:
    # only the checkpoint still says it was the lift
    del cfg["render"]["views"], cfg["selector"]["bins"], cfg["curriculum"]["stages"]
    for k in ("baseline_prompt", "prompts", "single_prompt"):
        del cfg["scorer"][k]
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    before = sorted(p.name for p in run.rglob("*"))
    capsys.readouterr()
    assert cli_main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trained on task fetch_lift" in err[0], err
    assert sorted(p.name for p in run.rglob("*")) == before


def test_the_scripted_expert_completes_all_four_and_its_failures_do_not(kitchen, env):
    """The expert's waypoints, tracked through the Jacobian of the observed joints, open the
    microwave, move the kettle, switch the light on and open the cabinet within the horizon; the
    failure scripts stall short of every handle, or stop after two subtasks."""
    want = {"expert": [1.0] * 4, "stall": [0.0] * 4, "half": [1.0, 1.0, 0.0, 0.0]}
    for kind, completed in want.items():
        ex = kitchen.make_expert(kind)
        ex.reset()
        obs, _ = env.reset(seed=3, options={"difficulty": 1.0})
        for _ in range(kitchen.horizon):
            obs, r, term, trunc, info = env.step(ex(obs))
            if term or trunc:
                break
        assert obs["completed"].tolist() == completed, kind
        assert info["rmtl/success"] == (kind == "expert")
    with pytest.raises(ValueError, match="unknown script"):
        kitchen.make_expert("nope")


@pytest.mark.slow
def test_the_reward_report_runs_on_the_kitchen(tmp_path):
    """The report's expert, failed and reversed episodes on the kitchen, with the PRIVILEGED
    surrogate (states only, no rendering)."""
    import json

    out = tmp_path / "r"
    code = cli_main(
        [
            "reward-report",
            "kitchen/surrogate",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--bootstrap",
            "50",
        ]
    )
    assert code == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["episodes"]["expert_success"] == 1.0 and rep["episodes"]["failed_success"] == 0.0


def test_a_task_without_failures_is_refused_by_the_report_in_one_line(kitchen, tmp_path, capsys):
    import dataclasses

    from rmtl.tasks import register, unregister

    priv = dataclasses.replace(kitchen.privileged, failure_kinds=())
    register(dataclasses.replace(kitchen, name="kitchen_nofail", privileged=priv), replace=True)
    try:
        code = cli_main(
            [
                "reward-report",
                "kitchen/surrogate",
                "--set",
                "task=kitchen_nofail",
                "--episodes",
                "2",
                "--out",
                str(tmp_path / "r"),
            ]
        )
    finally:
        unregister("kitchen_nofail")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no scripted failures" in err[0], err
    assert not (tmp_path / "r").exists()


def test_an_env_class_that_is_no_task_env_is_one_line(kitchen):
    import dataclasses

    def with_env(path):
        return dataclasses.replace(kitchen, scene=dataclasses.replace(kitchen.scene, env=path))

    with pytest.raises(RmtlError, match="not an rmtl.envs.task_env.TaskEnv subclass"):
        make_env(with_env("collections:OrderedDict"))
    with pytest.raises(RmtlError, match="does not import"):
        make_env(with_env("no_such_module_xyz:Env"))
    with pytest.raises(ValueError, match="module:Class"):
        with_env("NoColon")


def test_a_spec_with_a_record_of_the_wrong_kind_is_one_line(kitchen):
    import dataclasses

    with pytest.raises(TypeError, match="rule must be a rmtl.tasks.base.RuleSpec, got function"):
        dataclasses.replace(kitchen, rule=fk.rule)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # starts a local Ray instance
def test_kitchen_sweeps_through_ray_tune_with_its_report(tmp_path):
    """`rmtl sweep` of a kitchen preset (a tiny SAC oracle trial on Ray Tune), reported with its
    per-subtask rates -- nothing outside the task module, its presets and its env class."""
    pytest.importorskip("ray.tune")
    import json

    sets = ", ".join(f"{o.split('=', 1)[0]}: {o.split('=', 1)[1]}" for o in TINY_OFF)
    f = tmp_path / "k.yaml"
    f.write_text(
        f"out_dir: {tmp_path}\nseeds: [0]\nresources: {{cpu: 1}}\neval: {{episodes: 2, n_envs: 1}}\n"
        f"set: {{{sets}, run.threads: 1, run.total_steps: 80}}\n"
        "trials:\n  - {name: k, preset: kitchen/oracle}\n"
    )
    assert cli_main(["sweep", str(f)]) == 0
    sweep = tmp_path / "k"
    state = json.loads((sweep / "state" / "k-seed0.json").read_text())
    assert state["status"] == "done"
    cfg = yaml.safe_load((sweep / "trials" / "k-seed0" / "config.yaml").read_text())
    assert cfg["task"] == "franka_kitchen" and cfg["run"]["total_steps"] == 80
    report = (sweep / "report.md").read_text()
    assert "k (PRIVILEGED)" in report, report[-2000:]
