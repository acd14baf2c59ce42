"""``rmtl reward-report --recorded DIR``: the report on recorded episodes."""

import json

import numpy as np
import pytest

from rmtl.cli import main
from rmtl.eval.recorded import load_recorded, write_episode

ARGS = ["--bootstrap", "20", "--variants", "base,shaping=literal,alpha=0.5"]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """The smoke preset's report (rendered frames, random-weight PE-Core-T), episodes saved."""
    root = tmp_path_factory.mktemp("recorded")
    rc = main(
        [
            "reward-report",
            "smoke",
            "--episodes",
            "2",
            "--out",
            str(root / "sim"),
            "--save-episodes",
            str(root / "episodes"),
            *ARGS,
        ]
    )
    assert rc == 0
    return root


def _assert_close(got, want, path="report", rel=1e-6):
    """Equal trees: the same keys, lengths and strings, and numbers within ``rel``."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), path
        for k in want:
            _assert_close(got[k], want[k], f"{path}.{k}", rel)
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            _assert_close(g, w, f"{path}[{i}]", rel)
    elif isinstance(want, float) and not isinstance(want, bool):
        assert got == pytest.approx(want, rel=rel, abs=1e-12, nan_ok=True), path
    else:
        assert got == want, path


def test_the_close_comparison_can_fail():
    _assert_close({"a": [1.0, "x"]}, {"a": [1.0 + 1e-9, "x"]})
    for bad in ({"a": [1.001, "x"]}, {"a": [1.0, "y"]}, {"a": [1.0]}, {"b": [1.0, "x"]}):
        with pytest.raises(AssertionError):
            _assert_close(bad, {"a": [1.0, "x"]})


def _strip(rep):
    return {k: rep[k] for k in ("variants", "views", "episodes")}


@pytest.mark.slow
def test_the_report_on_recorded_episodes_equals_the_simulated_one(simulated):
    eps = sorted((simulated / "episodes").glob("*.npz"))
    assert [p.name.split("-")[1] for p in eps] == ["expert"] * 2 + ["failed"] * 2 + ["reversed"] * 2
    rc = main(
        [
            "reward-report",
            "smoke",
            "--recorded",
            str(simulated / "episodes"),
            "--out",
            str(simulated / "rec"),
            *ARGS,
        ]
    )
    assert rc == 0
    sim = json.loads((simulated / "sim" / "report.json").read_text())
    rec = json.loads((simulated / "rec" / "report.json").read_text())
    # equal to float32 rounding: the recorded frames are embedded in other batch sizes than the
    # simulated ones, and on some CPUs the matmul kernels round differently by batch (1e-8)
    _assert_close(_strip(rec), _strip(sim))
    assert rec["recorded"].endswith("episodes") and rec["progress"] == "given per frame"
    assert sorted(rec["figures"]) == sorted(sim["figures"])


@pytest.mark.slow
def test_recorded_without_progress_or_reversed_episodes_uses_time_and_makes_them(
    simulated, tmp_path
):
    """A user's folder: successful and failed episodes, labels, no progress, no kinds."""
    for p in sorted((simulated / "episodes").glob("*.npz")):
        with np.load(p) as z:
            if str(z["kind"]) == "reversed":
                continue
            write_episode(
                tmp_path / "eps" / p.stem,
                z["frames"],
                micro_task=z["micro_task"],
                success=bool(z["success"]),
                views=z["views"],
            )
    out = tmp_path / "rep"
    assert (
        main(
            [
                "reward-report",
                "smoke",
                "--recorded",
                str(tmp_path / "eps"),
                "--out",
                str(out),
                "--bootstrap",
                "0",
                "--variants",
                "base",
            ]
        )
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    assert rep["episodes"]["reversed"] == 2 and rep["progress"].startswith("time t/T")
    assert "alpha_state_sweep.png" not in rep["figures"]  # no state features recorded


def test_mp4_episodes_are_read_view_by_view(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    frames = np.zeros((6, 32, 32, 3), np.uint8)
    frames[:, :, :16] = 200
    for view in ("front", "side"):
        imageio.mimwrite(tmp_path / f"ep0.{view}.mp4", frames, fps=10, macro_block_size=16)
    (tmp_path / "ep0.json").write_text(json.dumps({"success": True, "micro_task": [0] * 6}))
    (ep,) = load_recorded(tmp_path, 3)
    assert ep["frames"].shape == (6, 2, 32, 32, 3) and ep["views"] == ["front", "side"]
    assert abs(int(ep["frames"][0, 0, 5, 5, 0]) - 200) < 10  # lossy, but the picture


def _bad(tmp_path, capsys, folder):
    rc = main(["reward-report", "smoke", "--recorded", str(folder), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()
    return err


def test_bad_recorded_folders_are_one_line_exit_2(tmp_path, capsys):
    f = np.zeros((4, 2, 16, 16, 3), np.uint8)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no episodes" in _bad(tmp_path, capsys, empty)
    video = tmp_path / "video"
    video.mkdir()
    (video / "ep.mp4").write_bytes(b"not a video at all")
    (video / "ep.json").write_text('{"success": true, "micro_task": [0]}')
    assert "does not decode" in _bad(tmp_path, capsys, video)
    labels = tmp_path / "labels"
    write_episode(labels / "a", f, micro_task=[0, 1, 2], success=True)
    assert "3 micro_task labels for 4 frames" in _bad(tmp_path, capsys, labels)
    sizes = tmp_path / "sizes"
    write_episode(sizes / "a", f, micro_task=[0] * 4, success=True)
    write_episode(sizes / "b", f[:, :, :8, :8], micro_task=[0] * 4, success=False)
    assert "different sizes" in _bad(tmp_path, capsys, sizes)
    unmarked = tmp_path / "unmarked"
    write_episode(unmarked / "a", f, micro_task=[0] * 4)
    assert "succeeded" in _bad(tmp_path, capsys, unmarked)
    nolabels = tmp_path / "nolabels"
    write_episode(nolabels / "a", f, success=True)
    assert "no micro_task labels" in _bad(tmp_path, capsys, nolabels)
    assert "not a folder" in _bad(tmp_path, capsys, tmp_path / "missing")


def test_the_format_docs_writer_example_runs_and_reads_back(tmp_path, monkeypatch):
    import re
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "recorded_episodes.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", doc, re.S)
    assert len(code.strip().splitlines()) <= 20
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "recorded_episodes.md", "exec"), {})
    eps = load_recorded(tmp_path / "episodes", 3)
    assert [e["kind"] for e in eps] == ["expert", "failed", "expert", "failed"]
    assert eps[0]["frames"].shape == (30, 2, 64, 64, 3) and eps[0]["views"] == ["front", "side"]
