"""The suite's own scheduling: test groups ordered by measured duration, longest first."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests import conftest

ROOT = Path(__file__).resolve().parents[1]


class _Item:
    def __init__(self, nodeid: str, group: str | None = None):
        self.nodeid = nodeid
        self.markers = [pytest.mark.xdist_group(group).mark] if group else []

    def get_closest_marker(self, name):
        return next((m for m in self.markers if m.name == name), None)

    def add_marker(self, mark):
        self.markers.append(mark.mark)


def test_groups_run_longest_first_and_an_unlisted_file_counts_as_the_median(tmp_path, monkeypatch):
    durations = tmp_path / "durations.json"
    durations.write_text(json.dumps({"a.py": 5, "b.py": 50, "r1.py": 30, "r2.py": 40, "c.py": 1}))
    monkeypatch.setattr(conftest, "DURATIONS", durations)
    items = [
        _Item("a.py::t1"),
        _Item("a.py::t2"),
        _Item("b.py::t"),
        _Item("r1.py::t", "ray"),
        _Item("new.py::t"),  # not measured yet: the median, 30
        _Item("c.py::t"),
        _Item("r2.py::t", "ray"),  # the ray group: 30 + 40
    ]
    conftest.pytest_collection_modifyitems(None, items)
    assert [i.nodeid for i in items] == [
        "r1.py::t",
        "r2.py::t",
        "b.py::t",
        "new.py::t",
        "a.py::t1",
        "a.py::t2",
        "c.py::t",
    ]
    durations.unlink()  # no file: collection order, every file its own group
    items = [_Item("c.py::t"), _Item("b.py::t")]
    conftest.pytest_collection_modifyitems(None, items)
    assert [i.nodeid for i in items] == ["c.py::t", "b.py::t"]
    assert items[0].get_closest_marker("xdist_group").args == ("c.py",)


def test_the_durations_file_is_written_from_a_junit_report(tmp_path):
    junit = tmp_path / "j.xml"
    junit.write_text(
        '<testsuites><testsuite name="pytest">'
        '<testcase classname="tests.test_suite_order" name="a" time="1.5"/>'
        '<testcase classname="tests.test_suite_order" name="b" time="2.0"/>'
        '<testcase classname="tests.envs.test_worker" name="c" time="7.25"/>'
        "</testsuite></testsuites>"
    )
    out = tmp_path / "d.json"
    script = ROOT / "scripts" / "test_durations.py"
    proc = subprocess.run(
        [sys.executable, str(script), str(junit), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(out.read_text())
    assert got == {"tests/envs/test_worker.py": 7.2, "tests/test_suite_order.py": 3.5}
    assert list(got) == ["tests/envs/test_worker.py", "tests/test_suite_order.py"]


def test_the_committed_durations_name_files_that_exist():
    listed = json.loads(conftest.DURATIONS.read_text())
    missing = [p for p in listed if not (ROOT / p).is_file()]
    assert not missing, f"tests/durations.json lists removed files: {missing}"
