"""A non-editable install ships the presets (package data) and finds them from anywhere."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_ships_presets_and_they_load_from_another_directory(tmp_path):
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            str(ROOT),
            "-w",
            str(tmp_path / "whl"),
        ],
        check=True,
        cwd=tmp_path,
        capture_output=True,
    )
    (wheel,) = (tmp_path / "whl").glob("rmtl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for preset in (
        "smoke",
        "oracle",
        "surrogate",
        "surrogate/easy",
        "paper/stage1_rmtl",
        "paper/stage2_rmtl",
        "stage2/oracle",
        "sweeps/oracle_150k",
        "sweeps/paper_grid",
    ):
        assert f"rmtl/configs/{preset}.yaml" in names, preset
    site = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--target",
            str(site),
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "import rmtl.config.load as l; from rmtl.config.load import load_config; "
        f"assert l.__file__.startswith({str(site)!r}), l.__file__; "
        "print(load_config('smoke').preset, load_config('surrogate/hard').preset)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(site), "PATH": ""},
    )
    assert out.returncode == 0, out.stderr[-1000:]
    assert out.stdout.split() == ["smoke", "surrogate/hard"]
