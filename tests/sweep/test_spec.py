"""Sweep files: validation (one line naming the key), expansion and trial naming."""

from __future__ import annotations

import pytest

from rmtl.errors import ConfigError
from rmtl.sweep.spec import SWEEP_DIR, expand, load_sweep, parse_sweep


def _spec(**kw):
    data = {"trials": [{"preset": "oracle"}], **kw}
    return parse_sweep(data)


def test_expansion_names_seeds_and_overrides_in_order():
    spec = _spec(
        seeds=[3, 4],
        set={"run.total_steps": 1000, "run.threads": 1},
        trials=[
            {"preset": "oracle"},
            {"preset": "oracle", "name": "flat", "set": ["env.phases=false"], "seeds": [9]},
            {"preset": "ablations/no_curriculum", "resources": {"cpu": 2, "gpu": 0.5}},
        ],
    )
    trials = expand(spec)
    assert [t.name for t in trials] == [
        "oracle-seed3",
        "oracle-seed4",
        "flat-seed9",
        "ablations-no_curriculum-seed3",
        "ablations-no_curriculum-seed4",
    ]
    assert trials[0].overrides == ["run.total_steps=1000", "run.threads=1", "run.seed=3"]
    # the entry's own overrides come after the sweep's, the seed last
    assert trials[2].overrides == [
        "run.total_steps=1000",
        "run.threads=1",
        "env.phases=false",
        "run.seed=9",
    ]
    assert trials[0].resources.cpu == 1 and trials[0].resources.gpu == 0
    assert trials[3].resources.cpu == 2 and trials[3].resources.gpu == 0.5
    assert trials[2].run_dir("S").as_posix() == "S/trials/flat-seed9"


def test_mapping_values_become_yaml_overrides():
    spec = _spec(
        trials=[
            {
                "preset": "oracle",
                "set": {"curriculum.stages": [{"difficulty": 1.0, "d_range": [1.0, 1.0]}]},
            }
        ]
    )
    (t,) = expand(spec)
    from rmtl.config.load import load_config

    cfg = load_config(t.preset, t.overrides)
    assert len(cfg.curriculum.stages) == 1 and cfg.curriculum.stages[0].d_range == (1.0, 1.0)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"trials": []}, "trials"),
        ({}, "trials"),
        ({"trials": [{"preset": "oracle"}], "seeds": []}, "seeds"),
        ({"trials": [{"preset": "oracle"}], "sedes": [1]}, "sedes"),
        ({"trials": [{"preset": "oracle", "gpu": 1}]}, "trials.0.gpu"),
        ({"trials": [{"preset": "oracle"}], "resources": {"cpu": 0}}, "resources.cpu"),
        ({"trials": [{"preset": "oracle"}], "resources": {"gpu": -1}}, "resources.gpu"),
        ({"trials": [{"preset": "oracle"}], "eval": {"episodes": 0}}, "eval.episodes"),
        ({"trials": [{"preset": "oracle"}], "set": 5}, "set"),
        ({"trials": [{"preset": "oracle"}], "name": "../x"}, "name"),
        ({"trials": [{"preset": "oracle", "name": "a/b"}]}, "trials.0.name"),
        ({"trials": [{"preset": "oracle"}], "max_concurrent": 0}, "max_concurrent"),
    ],
)
def test_bad_sweep_files_are_one_line_naming_the_key(data, key):
    with pytest.raises(ConfigError) as info:
        parse_sweep(data, "s.yaml")
    msg = str(info.value)
    assert "\n" not in msg and f"'{key}'" in msg and msg.startswith("s.yaml")


def test_bad_trials_are_caught_before_anything_runs():
    with pytest.raises(ConfigError, match=r"trials\[0\] \(nope\).*not found"):
        expand(_spec(trials=[{"preset": "nope"}]))
    with pytest.raises(ConfigError, match=r"trials\[0\].*ppo.learning_rate"):
        expand(_spec(trials=[{"preset": "oracle", "set": ["ppo.learning_rate=-1"]}]))
    with pytest.raises(ConfigError, match=r"trials\[1\]: label 'oracle'"):
        expand(_spec(trials=[{"preset": "oracle"}, {"preset": "oracle"}]))
    with pytest.raises(ConfigError, match="Stage-2"):
        expand(_spec(trials=[{"preset": "stage2/oracle"}]))


def test_top_level_must_be_a_mapping_and_unknown_file_lists_shipped(tmp_path):
    with pytest.raises(ConfigError, match="mapping"):
        parse_sweep([1, 2])
    with pytest.raises(ConfigError, match="oracle_150k"):
        load_sweep("no_such_sweep")
    bad = tmp_path / "bad.yaml"
    bad.write_text("trials: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_sweep(bad)


@pytest.mark.parametrize("path", sorted(SWEEP_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_sweeps_load_and_every_trial_validates(path):
    spec, _ = load_sweep(path)
    assert spec.name == path.stem
    assert len(expand(spec)) >= 4


def test_sweep_files_are_not_presets():
    from rmtl.config.load import load_config

    with pytest.raises(ConfigError, match="not found"):
        load_config("sweeps/oracle_150k")


def test_tunes_warning_about_never_started_trials_is_dropped_and_no_other():
    import logging

    from rmtl.sweep.run import _not_unstarted_trials

    def rec(msg):
        return logging.LogRecord("ray", logging.WARNING, __file__, 1, msg, None, None)

    unstarted = (
        "Failed to fetch metrics for 2 trial(s):\n"
        "- a-seed0: FileNotFoundError('Could not fetch metrics for a-seed0: both result.json "
        "and progress.csv were not found at /x')\n"
        "- b-seed0: FileNotFoundError('... were not found at /y')"
    )
    assert not _not_unstarted_trials(rec(unstarted))
    other = "Failed to fetch metrics for 1 trial(s):\n- a-seed0: ValueError('bad csv')"
    assert _not_unstarted_trials(rec(other))
    assert _not_unstarted_trials(rec("something else entirely"))
