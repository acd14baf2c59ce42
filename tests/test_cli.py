import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from rmtl.cli import build_parser, main


def test_help_for_every_subcommand(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage: rmtl" in capsys.readouterr().out


def test_sweep_help_names_the_shipped_sweeps(capsys):
    """The list comes from the package's configs/sweeps (it read an empty folder once, after the
    commands moved into rmtl/commands)."""
    from rmtl.config.load import CONFIG_DIR

    shipped = sorted(p.stem for p in (CONFIG_DIR / "sweeps").glob("*.yaml"))
    assert "oracle_150k" in shipped
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the help text
    assert f"or a shipped one: {', '.join(shipped)})" in out


def test_bad_argument_is_one_line_exit_2():
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "render", "--difficulty", "x"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", "render", "--difficulty", "2"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--difficulty must be in [0, 1]" in r.stderr


def test_render_png_and_gif(tmp_path):
    out = tmp_path / "views.png"
    assert (
        main(
            ["render", "--difficulty", "0", "--seed", "1", "--out", str(out), "--resolution", "48"]
        )
        == 0
    )
    im = np.asarray(Image.open(out))
    assert im.shape[1] == 6 * 48 and im.std() > 10
    gif = tmp_path / "ep.gif"
    assert (
        main(
            [
                "render",
                "--episode",
                "scripted",
                "--out",
                str(gif),
                "--resolution",
                "32",
                "--views",
                "front,side",
            ]
        )
        == 0
    )
    assert Image.open(gif).n_frames > 5


def test_score_plot(tmp_path, capsys):
    out = tmp_path / "reward.png"
    rc = main(
        [
            "score",
            "smoke",
            "--set",
            "render.views=[front,side]",
            "--set",
            "vlm.image_size=32",
            "--out",
            str(out),
        ]
    )
    assert rc == 0 and out.exists()
    series = json.loads(out.with_suffix(".json").read_text())
    n = len(series["raw"])
    assert n > 5 and np.array(series["per_view"]).shape == (n, 2)
    assert set(series["phase"]) == {0, 1, 2}  # the scripted pick passes through all micro-tasks
    assert series["success"][-1] and series["pretrained"] is None
    np.testing.assert_allclose(np.array(series["per_view"]).mean(axis=1), series["raw"], atol=1e-6)
    assert all(-1 <= s <= 0 for s in series["shaped"])


@pytest.mark.parametrize(
    "argv", [["render", "--out", "x.png"], ["train", "oracle", "--set", "run.total_steps=10"]]
)
def test_unusable_gl_backend_is_one_line(argv, tmp_path):
    import os

    env = {**os.environ, "MUJOCO_GL": "bogus"}
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "MUJOCO_GL=egl" in lines[0]


def test_missing_weights_offline_stops_training_in_one_line(monkeypatch, tmp_path, capsys):
    from rmtl.vlm import embedder

    monkeypatch.setattr(embedder, "_cached_hub_file", lambda repo: None)
    monkeypatch.setattr(embedder, "_hub_reachable", lambda timeout=3.0: False)
    rc = main(
        [
            "train",
            "paper/stage1_rmtl",
            "--set",
            "vlm.model=PE-Core-T-16-384",
            "--set",
            f"run.out_dir={tmp_path}",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "cannot fetch VLM weights PE-Core-T-16-384" in err[0] and "vlm.pretrained=" in err[0]
    assert not any(tmp_path.iterdir())  # no half-made run directory left behind


def test_every_option_with_a_default_says_it_in_its_help():
    """Each option's rendered help entry shows its default value (argparse alone shows none),
    and no "%%" is left unformatted."""
    import argparse

    from rmtl.cli import build_parser

    subs = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)][0]
    missing = []
    for name, sp in subs.choices.items():
        assert "%%" not in sp.format_help(), name
        for a in sp._actions:
            if not a.option_strings or argparse.SUPPRESS in (a.help, a.default):
                continue
            if isinstance(a.default, (int, float, str)) and not isinstance(a.default, bool):
                entry = " ".join(sp._get_formatter()._format_action(a).split())
                if "default" not in entry or (str(a.default) not in entry and "default:" in entry):
                    missing.append((name, a.option_strings[-1], a.default))
    assert not missing, missing
    entry = [a for a in subs.choices["eval"]._actions if "--episodes" in a.option_strings][0]
    assert "(default: 1000)" in subs.choices["eval"]._get_formatter()._format_action(entry)
