"""Tasks as data: the registry, the shipped tasks' facts, a toy task added from a test file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rmtl.cli import main as cli_main
from rmtl.config.load import load_config
from rmtl.errors import ConfigError, RmtlError
from rmtl.tasks import (
    MicroTask,
    StartState,
    TaskSpec,
    get_task,
    register,
    task_names,
    unregister,
)
from rmtl.tasks import fetch_common as fc
from rmtl.tasks.base import Chain, Privileged, Report, RuleSpec, Starts, Success
from rmtl.train.callbacks import TIMING_COLUMNS
from tests.train.test_train import TINY, rows

PIN = Path(__file__).parents[1] / "data" / "pin_tiny_runs.json"


# -- the refactor keeps every number of the lift task -----------------------------------------
@pytest.mark.parametrize("preset", ["oracle", "surrogate"])
def test_lift_runs_match_the_metrics_pinned_before_tasks_were_data(preset, tmp_path):
    """tests/data/pin_tiny_runs.json was written by the same tiny runs at the commit before the
    task layer (every metrics row but its timings, every eval row)."""
    from rmtl.train.run import run_training

    # pinned under `calibrated`, the default then (`banded` is the default since)
    shaping = ["shaping.mode=calibrated"] if preset == "surrogate" else []
    cfg = load_config(preset, [*TINY, f"run.out_dir={tmp_path}", "run.name=run", *shaping])
    run_training(cfg, argv=["test"])
    # one pin per CPU seen: on a second CPU the first rows differ by 1e-9 and the surrogate
    # run's trajectory forks at one rule switch; on a third the surrogate's noise (keyed on the
    # state's bytes) is drawn anew from the first frame (each file's _note says which CPU)
    pins = [json.loads(f.read_text())[preset] for f in sorted(PIN.parent.glob(PIN.stem + "*.json"))]
    assert len(pins) >= 3
    got = [
        {k: v for k, v in r.items() if k not in TIMING_COLUMNS}
        for r in rows(tmp_path / "run" / "metrics.jsonl")
    ]
    # Same keys, same integers and flags, floats to 1e-6: a refactor that moved a number moves it
    # far more; last-bit float differences come from the CPU (MuJoCo and BLAS take other
    # vector paths on other machines: 1e-9 relative seen between two of this project's hosts, and
    # 3e-9 absolute on an approx-KL of 1.6e-5, a difference of near-equal log-probabilities).
    evals = rows(tmp_path / "run" / "eval.jsonl")
    from rmtl.train.run import machine_facts

    assert any(_close(got, w["metrics"]) and _close(evals, w["eval"]) for w in pins), (
        f"no pin matches on this machine ({machine_facts()}); on a CPU not seen before, run "
        "these tiny runs at the pinning commit e1945f2 and at HEAD: where the two agree, the "
        "refactor kept the numbers, and their rows are this CPU's pin (tests/data, with a _note)"
    )


def _close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
            return a == b
        return a == pytest.approx(b, rel=1e-6, abs=1e-8)
    return a == b and type(a) is type(b)


# -- the registry ------------------------------------------------------------------------------
def test_shipped_tasks_and_the_default():
    assert {"fetch_lift", "fetch_pick_place", "fetch_push"} <= set(task_names())
    assert get_task().name == "fetch_lift" == load_config("oracle").task
    lift, pp, push = get_task("fetch_lift"), get_task("fetch_pick_place"), get_task("fetch_push")
    assert (lift.n_phases, pp.n_phases, push.n_phases) == (3, 4, 3)
    assert pp.phase_names[-1] == "transport" and pp.state_dim == 28 == push.state_dim
    assert lift.state_dim == 25


def test_an_unknown_task_is_one_line(capsys):
    with pytest.raises(ConfigError, match="task: unknown task 'nope'; tasks: .*fetch_lift"):
        load_config("oracle", ["task=nope"])
    assert cli_main(["config", "oracle", "--set", "task=nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown task 'nope'" in err[0]
    assert cli_main(["tasks", "nope"]) == 2


def test_prompts_must_match_the_tasks_micro_tasks():
    with pytest.raises(ConfigError, match="fetch_pick_place has 4 micro-tasks"):
        load_config("pick_place/oracle", ["scorer.prompts=[a,b,c]"])
    with pytest.raises(ConfigError, match="selector.bins: need 4 values"):
        load_config("pick_place/oracle", ["selector.bins=[0.04,0.15]"])


def test_task_defaults_fill_only_what_the_config_leaves_unset():
    cfg = load_config("pick_place/oracle")
    pp = get_task("fetch_pick_place")
    assert cfg.scorer.prompts == pp.prompts and cfg.env.max_episode_steps == pp.horizon
    assert tuple(cfg.selector.bins) == pp.rule_bins
    cfg = load_config("pick_place/oracle", ["env.max_episode_steps=60"])
    assert cfg.env.max_episode_steps == 60


def test_rmtl_tasks_lists_micro_tasks_prompts_rule_and_success(capsys):
    assert cli_main(["tasks"]) == 0
    out = capsys.readouterr().out
    for name in ("fetch_lift", "fetch_pick_place", "fetch_push"):
        assert f"{name}:" in out
    assert (
        "3 transport" in out and '"a robot gripper moving the red cube to the green target"' in out
    )
    assert "d <= 0.04 and (h >= 0.02 or g <= 0.06) -> transport" in out


# -- the new tasks' facts ----------------------------------------------------------------------
def _state(grip, obj, goal, fingers=(0.05, 0.05)):
    s = np.zeros(28)
    s[0:3], s[3:6], s[6:9], s[9:11], s[25:28] = grip, obj, np.subtract(obj, grip), fingers, goal
    return s


def test_pick_place_rule_adds_transport_once_the_cube_is_held_off_the_table():
    pp = get_task("fetch_pick_place")
    rest, goal = fc.REST_HEIGHT, [1.2, 0.7, 0.7]
    obj = np.array([1.3, 0.75, rest])
    s = np.stack(
        [
            _state(obj + [0, 0, 0.30], obj, goal),  # far: approach
            _state(obj + [0, 0, 0.10], obj, goal),  # within 15 cm: align
            _state(obj, obj, goal),  # at the cube on the table: grasp
            _state(obj + [0, 0, 0.05], obj + [0, 0, 0.05], goal),  # held, lifted: transport
            # set down on a table goal: still transport (no fall back to grasp before success)
            _state(obj, obj, obj + [0.05, 0, 0]),
        ]
    )
    assert pp.rule(s, pp.rule_bins).tolist() == [0, 1, 2, 3, 3]
    # three thresholds (runs made before the near-goal clause): the set-down cube is grasp again
    assert pp.rule(s, pp.rule_bins[:3]).tolist() == [0, 1, 2, 3, 2]
    # a fifth, over-the-cube edge: a grip 10 cm beside the cube at its height approaches (to above
    # it) instead of aligning sideways into it; over the cube it still aligns
    side = np.stack(
        [_state(obj + [0.10, 0, 0], obj, goal), _state(obj + [0.01, 0, 0.1], obj, goal)]
    )
    assert pp.rule(side, pp.rule_bins).tolist() == [1, 1]
    assert pp.rule(side, (*pp.rule_bins, 0.03)).tolist() == [0, 1]
    assert pp.check_bins((*pp.rule_bins, 0.0)) and pp.check_bins((*pp.rule_bins, 0.03)) is None
    # the oracle bands rise in chain order and transport progress grows towards the goal
    lo = [b[0] for b in pp.oracle_bands]
    assert lo == sorted(lo)


def test_pick_place_env_success_is_the_cube_at_the_goal_and_the_goal_is_visible():
    from rmtl.envs.make import make_env

    pp = get_task("fetch_pick_place")
    env = make_env(pp, cameras=["front"], resolution=64)
    try:
        obs, _ = env.reset(seed=0, options={"difficulty": 1.0})
        assert obs["phase"].shape == (4,) and obs["observation"].shape == (25,)
        frame = env.render_views()[0].astype(int)
        green = (frame[..., 1] > 120) & (frame[..., 0] < 80) & (frame[..., 2] < 90)
        assert green.sum() > 0, "the goal marker is shown"
        expert, succeeded = pp.make_expert("expert"), False
        for _ in range(env.max_episode_steps):
            obs, r, term, trunc, info = env.step(expert(obs))
            if term or trunc:
                succeeded = term
                break
        assert succeeded and info["rmtl/goal_distance"] < 0.05 and r == 1.0
    finally:
        env.close()
    lift = make_env(get_task("fetch_lift"), cameras=["front"], resolution=64)
    try:
        lift.reset(seed=0)
        frame = lift.render_views()[0].astype(int)
        green = (frame[..., 1] > 120) & (frame[..., 0] < 80) & (frame[..., 2] < 90)
        assert green.sum() == 0, "the lift task hides the goal marker"
    finally:
        lift.close()


def test_pick_place_curriculum_starts_near_the_goal_and_never_on_it():
    pp = get_task("fetch_pick_place")
    rng = np.random.default_rng(0)
    for d in (0.0, 0.5, 1.0):
        for _ in range(200):
            st = pp.sample_start(rng, d, {"rest_height": fc.REST_HEIGHT})
            gap = np.linalg.norm(st.goal - st.object_pos)
            assert gap >= 0.08 - 1e-9
            if d == 0.0:
                np.testing.assert_allclose(st.goal, st.object_pos + [0, 0, 0.10])
    air = [
        pp.sample_start(rng, 1.0, {"rest_height": fc.REST_HEIGHT}).goal[2] > fc.REST_HEIGHT + 1e-6
        for _ in range(400)
    ]
    assert 0.4 < np.mean(air) < 0.6  # half the goals in the air, as gymnasium-robotics samples them


def test_push_rule_and_expert():
    from rmtl.envs.make import make_env

    push = get_task("fetch_push")
    obj, goal = np.array([1.3, 0.75, fc.REST_HEIGHT]), np.array([1.45, 0.75, fc.REST_HEIGHT])
    behind = obj - [0.05, 0, 0]
    s = np.stack(
        [
            _state(behind, obj, goal, (0, 0)),  # at the pushing pose: push
            _state(behind + [0.01, 0.01, 0.1], obj, goal, (0, 0)),  # over it: align
            _state(obj + [0, 0, 0.2], obj, goal, (0, 0)),  # over the cube: approach
        ]
    )
    assert push.rule(s, push.rule_bins).tolist() == [2, 1, 0]
    env = make_env(push)
    try:
        wins = 0
        for seed in range(5):
            obs, _ = env.reset(seed=seed, options={"difficulty": 0.5})
            expert = push.make_expert("expert")
            for _ in range(env.max_episode_steps):
                obs, _, term, trunc, info = env.step(expert(obs))
                if term or trunc:
                    break
            wins += bool(info["rmtl/success"])
        assert wins >= 4 and info["rmtl/moved"]
    finally:
        env.close()


def test_pick_place_transport_progress_by_hand():
    """Grip centred on a held cube: transport = 1 - min(g / 0.4, 1), g the cube-goal distance."""
    from types import SimpleNamespace

    pp = get_task("fetch_pick_place")
    h = fc.REST_HEIGHT
    obj = np.array([1.3, 0.75, h + 0.1])
    gs = [0.0, 0.05, 0.1, 0.2, 0.5]
    s = np.stack([_state(obj, obj, obj + [g, 0, 0]) for g in gs])
    batch = SimpleNamespace(
        states=s, facts={"grasped": np.ones(len(gs), bool), "rest_height": np.full(len(gs), h)}
    )
    want = [1.0, 0.875, 0.75, 0.5, 0.0]
    np.testing.assert_allclose(pp.progress(batch)[:, 3], want, atol=1e-12)


def test_push_progress_by_hand():
    """Goal 0.15 m ahead of the cube, so the pushing pose is 0.05 m behind it and the hover point
    0.06 m above that. Grip 0.2 m above the cube: approach = 1 - ||grip - hover|| / 0.5, align =
    1 - ||grip - pose|| / 0.1 (clipped), push = 0.3 at_pose + 0.7 (1 - 0.15 / 0.3) with
    at_pose = (0.08 - ||grip - pose||) / 0.04 clipped to [0, 1]."""
    from types import SimpleNamespace

    push = get_task("fetch_push")
    h = fc.REST_HEIGHT
    obj, goal = np.array([1.3, 0.75, h]), np.array([1.45, 0.75, h])
    pose = obj - [0.05, 0, 0]
    s = np.stack(
        [
            _state(obj + [0, 0, 0.2], obj, goal),
            _state(pose + [0, 0, 0.06], obj, goal),
            _state(pose + [0, 0, 0.03], obj, goal),
        ]
    )
    got = push.progress(SimpleNamespace(states=s))
    hover = np.hypot(0.05, 0.14)
    np.testing.assert_allclose(got[:, 0], [1 - hover / 0.5, 1.0, 1 - 0.03 / 0.5], atol=1e-12)
    np.testing.assert_allclose(got[:, 1], [0.0, 0.4, 0.7], atol=1e-12)
    np.testing.assert_allclose(got[:, 2], [0.35, 0.3 * 0.5 + 0.35, 0.3 + 0.35], atol=1e-12)


# -- a task added from outside the package --------------------------------------------------------
def _with(spec: TaskSpec, record: str, **changes) -> TaskSpec:
    """``spec`` with fields of one of its records changed."""
    import dataclasses

    return dataclasses.replace(
        spec, **{record: dataclasses.replace(getattr(spec, record), **changes)}
    )


def _toy_task() -> TaskSpec:
    """Two micro-tasks on the Fetch table: reach above the cube, then touch it (success: grip
    within 3 cm of the cube centre for one step)."""

    def rule(states, bins):
        return (fc.gripper_object_distance(states) <= bins[0]).astype(np.int64)

    def outcomes(state, ctx):
        d = float(np.linalg.norm(state[3:6] - state[0:3]))
        return {"success": d <= 0.03, "near": d <= 0.1}

    def sample_start(rng, d, scene):
        lo, hi = fc.object_region()
        obj = np.array([*rng.uniform(lo, hi), scene["rest_height"]])
        glo, ghi = fc.gripper_region()
        grip = fc.interpolate_start(obj + [0, 0, 0.08], rng.uniform(glo, ghi), d, obj)
        return StartState(obj, obj.copy(), grip, 0.05)

    def progress(batch):
        d = fc.gripper_object_distance(batch.states)
        return np.stack([1 - np.clip(d / 0.5, 0, 1), 1 - np.clip(d / 0.1, 0, 1)], axis=1)

    class Toucher:
        phase = 0

        def reset(self):
            self.phase = 0

        def __call__(self, obs):
            s = obs["observation"]
            return np.clip(np.r_[10 * s[6:9], 1.0], -1, 1)

    class Lazy(Toucher):
        def __call__(self, obs):
            return np.zeros(4)

    return TaskSpec(
        name="toy_touch",
        title="touch the cube (a toy task defined in a test file)",
        scene=fc.fetch_scene(default_views=("front", "side")),
        chain=Chain(
            micro_tasks=(
                MicroTask("reach", "a gripper above a red cube"),
                MicroTask("touch", "a gripper touching a red cube"),
            ),
            baseline_prompt="a gripper and a red cube",
            single_prompt="a gripper touching a cube",
        ),
        rule=RuleSpec(
            select=rule,
            bins=(0.1,),
            text="d <= {0} -> touch, else reach",
            check_bins=fc.check_increasing(1, "touch edge"),
        ),
        success=Success(
            outcomes=outcomes,
            outcome_keys=("near",),
            text="grip within 3 cm of the cube",
            streak=1,
            horizon=20,
        ),
        starts=Starts(sample=sample_start, curriculum=fc.PAPER_STAGES[-2:]),
        privileged=Privileged(
            progress=progress,
            oracle_bands=((-1.0, -0.5), (-0.5, 0.0)),
            dense=lambda b: fc.gripper_object_distance(b.states),
            make_expert=lambda kind: Toucher() if kind == "expert" else Lazy(),
            failure_kinds=("lazy",),
        ),
        report=Report(
            features=lambda s, rest: [("distance (m)", fc.gripper_object_distance(s))],
            dense_text="-d",
        ),
    )


@pytest.fixture
def toy_task():
    spec = register(_toy_task(), replace=True)
    yield spec
    unregister(spec.name)


@pytest.mark.slow
def test_a_task_registered_in_a_test_file_trains_evaluates_and_reports(toy_task, tmp_path, capsys):
    """No edit of the package: the spec above is all the toy task is."""
    from rmtl.eval.report import reward_report
    from rmtl.train.run import run_training

    over = [*TINY, "task=toy_touch", f"run.out_dir={tmp_path}", "run.name=run"]
    for preset in ("oracle", "surrogate"):
        cfg = load_config(preset, [*over[:-1], f"run.name={preset}"])
        assert (
            cfg.n_phases == 2
            and cfg.env.max_episode_steps == 20
            and cfg.render.views == ["front", "side"]
        )
        assert run_training(cfg, argv=["test"])["env_steps"] == 160
        m = rows(tmp_path / preset / "metrics.jsonl")
        assert {"share_reach", "share_touch"} <= set(m[-1])
        ev = rows(tmp_path / preset / "eval.jsonl")[-1]
        assert "near_rate" in ev and len(ev["phase_share"]) == 2
    assert (
        cli_main(
            [
                "eval",
                str(tmp_path / "oracle"),
                "--episodes",
                "4",
                "--json",
                str(tmp_path / "e.json"),
            ]
        )
        == 0
    )
    assert "near" in capsys.readouterr().out
    cfg = load_config("surrogate", ["task=toy_touch"])
    rep = reward_report(
        cfg, 2, tmp_path / "report", variant_names=["single_prompt"], n_boot=50, progress_bar=False
    )
    assert set(rep["variants"]["base"]["voc"]) == {"reach", "touch", "overall"}
    assert rep["episodes"]["expert"] == 2


@pytest.mark.slow
def test_a_task_without_outcome_keys_trains_and_evaluates(tmp_path):
    """The README's own example declares no outcomes: its first periodic evaluation crashed and
    lost the run."""

    from rmtl.train.run import run_training

    spec = register(_with(_toy_task(), "success", outcome_keys=()), replace=True)
    try:
        cfg = load_config(
            "oracle", [*TINY, "task=toy_touch", f"run.out_dir={tmp_path}", "run.name=r"]
        )
        assert run_training(cfg, argv=["test"])["env_steps"] == 160
        assert rows(tmp_path / "r" / "eval.jsonl")
    finally:
        unregister(spec.name)


def test_a_failing_periodic_evaluation_writes_a_checkpoint_first(tmp_path, monkeypatch):
    from rmtl.run import checkpoint as ck
    from rmtl.train import stage1
    from rmtl.train.run import run_training

    def broken(self, step):
        raise ValueError("evaluation broke")

    monkeypatch.setattr(stage1.Stage1Trainer, "evaluate", broken)
    cfg = load_config("oracle", [*TINY, f"run.out_dir={tmp_path}", "run.name=r"])
    with pytest.raises(RmtlError, match="periodic evaluation at env step") as e:
        run_training(cfg, argv=["test"])
    assert len(str(e.value).splitlines()) == 1 and "--resume" in str(e.value)
    assert ck.latest_checkpoint(tmp_path / "r") is not None
    assert "evaluation broke" in (tmp_path / "r" / "errors.log").read_text()


def test_a_task_whose_state_dim_misfits_its_observation_is_one_line(tmp_path, capsys):
    """It trained Stage 1 and crashed Stage 2 with a shape traceback."""

    spec = register(_with(_toy_task(), "scene", state_dim=24), replace=True)
    try:
        over = [*TINY, "task=toy_touch", f"run.out_dir={tmp_path}", "run.name=r"]
        rc = cli_main(["train", "oracle", *sum((["--set", o] for o in over), [])])
        assert rc == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "state_dim is 24 but its state_keys" in err[0], err
        assert "set state_dim=25" in err[0]
        assert not (tmp_path / "r").exists()  # nothing left behind
    finally:
        unregister(spec.name)


@pytest.mark.slow
def test_stage2_over_a_custom_task_takes_the_workers_task(toy_task, tmp_path):
    """It said "give a Stage-2 preset" without saying how: the default preset now takes the
    worker's task."""
    from rmtl.train.run import run_training
    from tests.train.test_stage2 import S2

    over = [*TINY, "task=toy_touch", f"run.out_dir={tmp_path}", "run.name=w", "eval.every_steps=0"]
    run_training(load_config("oracle", over), argv=["test"])
    s2 = [*S2, f"run.out_dir={tmp_path}", "run.name=s2", "run.total_steps=80"]
    rc = cli_main(
        ["train", "stage2", "--worker", str(tmp_path / "w"), *sum((["--set", o] for o in s2), [])]
    )
    assert rc == 0
    saved = (tmp_path / "s2" / "config.yaml").read_text()
    assert "task: toy_touch" in saved and "kind: manager" in saved


def test_an_entry_point_in_the_rmtl_tasks_group_registers_its_task(tmp_path, monkeypatch):
    """A package of the user's declares `[project.entry-points."rmtl.tasks"]`: get_task finds
    its task with no environment variable (its module imported on the first unknown name)."""
    import importlib.metadata as md
    import sys

    import rmtl.tasks as tasks

    (tmp_path / "ep_pkg_tasks.py").write_text(
        "import dataclasses\n"
        "from tests.tasks.test_tasks import _toy_task\n"
        "from rmtl.tasks import register\n"
        "register(dataclasses.replace(_toy_task(), name='ep_touch'), replace=True)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = md.EntryPoint(name="ep_touch", value="ep_pkg_tasks", group=tasks.ENTRY_POINTS)
    monkeypatch.setattr(
        md, "entry_points", lambda group=None: [ep] if group == tasks.ENTRY_POINTS else []
    )
    monkeypatch.delenv(tasks.TASKS_ENV, raising=False)
    monkeypatch.setattr(tasks, "_IMPORTED", set())
    try:
        assert tasks.get_task("ep_touch").name == "ep_touch"
        assert "ep_touch" in tasks.task_names()
        assert tasks._LOADED["ep_touch"].startswith("the rmtl.tasks entry point ep_touch")
    finally:
        tasks.unregister("ep_touch")
        sys.modules.pop("ep_pkg_tasks", None)


def test_the_pinned_comparison_can_fail():
    row = {"env_steps": 80, "reward_mean": -0.59, "approx_kl": None, "ok": True}
    assert _close([row], [{**row, "reward_mean": -0.59 * (1 + 1e-9)}])
    assert not _close([row], [{**row, "reward_mean": -0.59 * (1 + 1e-4)}])
    assert not _close([row], [{**row, "env_steps": 81}])
    assert not _close([row], [{**row, "approx_kl": 0.0}])
    assert not _close([row], [{k: v for k, v in row.items() if k != "ok"}])


def test_a_run_records_its_tasks_module_and_names_it_but_never_imports_it(tmp_path, monkeypatch):
    """A run of a task from RMTL_TASKS records the module (meta.json's task_module). Reading the
    run where the task is unknown is one ConfigError naming that module and the RMTL_TASKS to
    set -- the module is not imported on the run's word (a run directory cannot make rmtl run
    code): a planted meta.json naming a code-running file leaves no trace of it."""
    import json
    import sys

    import rmtl.tasks as tasks
    from rmtl.config.load import load_config, load_run_config
    from rmtl.errors import ConfigError
    from rmtl.train.run import write_run_files

    mod = tmp_path / "rec_tasks.py"
    marker = tmp_path / "imported"
    mod.write_text(
        "import dataclasses, pathlib\n"
        "from tests.tasks.test_tasks import _toy_task\n"
        "from rmtl.tasks import register\n"
        f"pathlib.Path({str(marker)!r}).touch()\n"
        "register(dataclasses.replace(_toy_task(), name='rec_touch'), replace=True)\n"
    )
    monkeypatch.setenv(tasks.TASKS_ENV, str(mod))
    monkeypatch.setattr(tasks, "_IMPORTED", set())
    try:
        cfg = load_config("oracle", ["task=rec_touch"])
        run = tmp_path / "run"
        run.mkdir()
        write_run_files(cfg, run, ["rmtl", "train"])
        assert json.loads((run / "meta.json").read_text())["task_module"] == str(mod.resolve())
        assert load_run_config(run).task == "rec_touch"  # RMTL_TASKS set: as before
        tasks.unregister("rec_touch")  # a fresh shell: RMTL_TASKS unset, nothing imported
        marker.unlink()
        monkeypatch.delenv(tasks.TASKS_ENV)
        monkeypatch.setattr(tasks, "_IMPORTED", set())
        with pytest.raises(ConfigError) as err:
            load_run_config(run)
        line = str(err.value)
        assert "its task 'rec_touch' is not known here" in line and "\n" not in line
        assert f"RMTL_TASKS={mod.resolve()}" in line
        assert not marker.exists() and "rec_touch" not in tasks.task_names()
        (run / "meta.json").write_text("{damaged")  # no record: RMTL_TASKS's word alone
        with pytest.raises(ConfigError, match="unknown task 'rec_touch'"):
            load_run_config(run)
    finally:
        tasks.unregister("rec_touch")
        sys.modules.pop("rmtl_user_tasks_rec_tasks", None)
    assert tasks.task_module("fetch_lift") is None  # a shipped task: nothing to record
