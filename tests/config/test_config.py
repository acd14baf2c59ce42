import re
import subprocess
import sys

import pytest

from rmtl.config.load import CONFIG_DIR, load_config, parse_override
from rmtl.errors import ConfigError

PRESETS = sorted(
    str(p.relative_to(CONFIG_DIR).with_suffix(""))
    for p in CONFIG_DIR.rglob("*.yaml")
    if p.parent.name != "sweeps"  # sweep files (rmtl sweep), not presets
)


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_loads(preset):
    cfg = load_config(preset)
    assert cfg.preset == preset


def test_paper_preset_is_the_paper_table():
    c = load_config("paper/stage1_rmtl")
    assert (c.vlm.model, c.vlm.pretrained, c.vlm.batch_size) == ("PE-Core-bigG-14-448", "meta", 64)
    assert c.render.views == ["wide_view", "front", "front_side", "isometric", "side", "close_up"]
    assert c.scorer.alpha == 0.9 and c.scorer.mode == "micro_task"
    assert c.scorer.baseline_prompt == "a robot gripper and a red cube on a table"
    assert c.scorer.prompts[1] == "a robot gripper pinching a red cube between two fingers"
    assert (c.shaping.init_lo, c.shaping.init_hi, c.shaping.rate, c.shaping.window) == (
        0.45,
        0.70,
        0.01,
        3,
    )
    assert (c.shaping.trend_weight, c.shaping.momentum_weight, c.shaping.drop_penalty) == (
        0.3,
        0.3,
        2.0,
    )
    p = c.ppo
    assert (p.n_steps, p.batch_size, p.n_epochs, p.learning_rate) == (40, 64, 10, 3e-4)
    assert (p.gamma, p.gae_lambda, p.clip_range, p.ent_coef, p.vf_coef, p.max_grad_norm) == (
        0.95,
        0.95,
        0.2,
        0.01,
        0.5,
        0.5,
    )
    assert p.net_arch == [256, 256] and p.normalize_obs
    assert c.env.n_envs == 16 and c.env.max_episode_steps == 40
    assert [s.threshold for s in c.curriculum.stages] == [0.5, 0.5, 0.45, 0.4, None]
    assert c.selector.bins == (0.04, 0.15)
    assert c.run.total_steps == 600_000


def test_ablations_change_only_what_they_name():
    base = load_config("paper/stage1_rmtl").model_dump()
    single = load_config("ablations/single_prompt_wide_view").model_dump()
    diff = {k for k in base if base[k] != single[k]}
    assert diff == {"preset", "scorer", "render", "env"}
    assert single["render"]["views"] == ["wide_view"]
    # one prompt, one task: the single-prompt baselines see no micro-task one-hot
    assert {k for k in base["env"] if base["env"][k] != single["env"][k]} == {"phases"}
    assert not load_config("ablations/single_prompt_6views").env.phases
    nc = load_config("ablations/no_curriculum").curriculum
    assert nc.enabled is False
    # the paper's random init: d = 1 for every episode, not the last stage's [0.75, 1]
    assert [tuple(s.d_range) for s in nc.stages] == [(1.0, 1.0)]
    assert load_config("ablations/plain_ppo").env.phases is False
    assert load_config("oracle").privileged and load_config("dense").privileged


def test_overrides():
    c = load_config("smoke", ["ppo.learning_rate=1e-4", "render.views=[front]", "run.name=x"])
    assert c.ppo.learning_rate == 1e-4 and c.render.views == ["front"] and c.run.name == "x"
    assert parse_override("a.b=[1, 2]") == (["a", "b"], [1, 2])


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("ppo.lerning_rate=1", "unknown config key 'ppo.lerning_rate'; allowed: batch_size"),
        (
            "scorer.mode=foo",
            "config key 'scorer.mode': Input should be 'micro_task' or 'single_prompt'",
        ),
        (
            "render.views=[front,nope]",
            "render.views: unknown camera(s) ['nope']; there are 6 cameras",
        ),
        ("scorer.alpha=1.5", "config key 'scorer.alpha'"),
        ("ppo.batch_size=100000", "ppo.batch_size: larger than one rollout"),
        ("noequals", "expected KEY=VALUE"),
        ("selector.bins=[0.2,0.1]", "selector.bins"),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_key(override, fragment):
    with pytest.raises(ConfigError) as e:
        load_config("smoke", [override])
    assert fragment in str(e.value) and "\n" not in str(e.value)


def test_cli_config_error_exit_code_and_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "train", "smoke", "--set", "ppo.gama=0.9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert lines == [lines[-1]] and "ppo.gama" in lines[0] and "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "train", "no/such"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "presets:" in r.stderr


def test_unknown_preset():
    with pytest.raises(ConfigError, match="not found"):
        load_config("nope")


# -- property: anything that validates runs; anything that does not is one line --------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FLOATS = st.one_of(
    st.floats(-1.0, 2.0), st.sampled_from([float("inf"), float("-inf"), float("nan"), 0.0, 1e-9])
)
_PROBES = {
    "ppo.learning_rate": _FLOATS,
    "ppo.clip_range": _FLOATS,
    "reward.success_bonus": _FLOATS,
    "reward.mode": st.sampled_from(["oracle", "dense", "sparse", "bogus"]),
    "shaping.mode": st.sampled_from(["calibrated", "banded", "literal", "none", "bogus"]),
    "env.max_episode_steps": st.integers(-2, 50),
    "env.phases": st.booleans(),
    "render.resolution": st.integers(-10, 3000),
    "eval.difficulty": st.floats(-0.5, 1.5),
    "selector.bins": st.tuples(st.floats(-0.1, 0.3), st.floats(-0.1, 0.3)),
    "curriculum.enabled": st.booleans(),
}


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.dictionaries(st.sampled_from(sorted(_PROBES)), st.none(), min_size=1, max_size=4), st.data()
)
def test_any_valid_config_runs_and_any_invalid_one_fails_in_one_line(keys, data):
    import numpy as np
    import yaml

    from rmtl.errors import ConfigError
    from rmtl.run.build import build_env_stack, make_term

    over = [
        f"{k}={yaml.safe_dump(data.draw(_PROBES[k]), default_flow_style=True).strip().removesuffix('...').strip()}"
        for k in keys
    ]
    try:
        cfg = load_config("oracle", ["env.n_envs=1", "ppo.batch_size=8", *over])
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    stack = build_env_stack(cfg, 1, 0, make_term(cfg), 32, vec_kind="dummy")
    try:
        stack.venv.reset()
        for _ in range(3):
            _, rew, _, _ = stack.venv.step(np.zeros((1, 4), dtype=np.float32))
            assert np.isfinite(rew).all()
    finally:
        stack.venv.close()


BOMB = (
    "[&a [1,1,1,1,1,1,1,1,1], &b [*a,*a,*a,*a,*a,*a,*a,*a,*a], &c [*b,*b,*b,*b,*b,*b,*b,*b,*b], "
    + (
        "&d [*c,*c,*c,*c,*c,*c,*c,*c,*c], &e [*d,*d,*d,*d,*d,*d,*d,*d,*d], &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]]"
    )
)


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("env.max_episode_steps=1", "below task fetch_lift's success streak"),
        ("render.resolution=big", "'model' (the VLM's input size) or a size in pixels"),
        ("run.out_dir=/tmp/" + "a" * 300, "unusable path"),
        (f"ppo.net_arch={BOMB}", "ppo.net_arch"),
    ],
)
def test_more_bad_values_are_short_one_line_errors(override, fragment):
    with pytest.raises(ConfigError, match=re.escape(fragment)) as e:
        load_config("oracle", [override])
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and len(msg) < 400, msg[:500]


def test_the_resolution_word_in_any_case_and_a_number_as_text():
    assert load_config("smoke", ["render.resolution=Model"]).render.resolution == "model"
    assert load_config("smoke", ["render.resolution=' 96'"]).render.resolution == 96


def test_a_preset_that_is_not_utf8_is_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_bytes(b"\xff\xfe run: 1")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(str(p))


def test_an_empty_mujoco_gl_is_egl():
    r = subprocess.run(
        [sys.executable, "-c", "import rmtl, os; print(os.environ['MUJOCO_GL'])"],
        capture_output=True,
        text=True,
        env={"MUJOCO_GL": "", "PATH": "/usr/bin:/bin"},
    )
    assert r.stdout.strip() == "egl", r.stderr


def test_banded_is_the_default_shaping_of_the_stage1_presets_and_calibrated_one_set_away():
    for preset in (
        "paper/stage1_rmtl",
        "surrogate",
        "smoke",
        "pick_place/stage1_rmtl",
        "push/surrogate",
    ):
        assert load_config(preset).shaping.mode == "banded", preset
    assert load_config("surrogate", ["shaping.mode=calibrated"]).shaping.mode == "calibrated"
