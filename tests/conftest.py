import json
import os
import statistics
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
# One intra-op thread per test process (and the rmtl processes tests start): the tests' nets are
# small, and two pytest-xdist workers on two cores with torch's default of a thread per core spin
# against each other (a SAC toy test: 64 s with the default, 10 s with one thread, machine loaded).
os.environ.setdefault("OMP_NUM_THREADS", "1")

import rmtl  # noqa: E402,F401  (sets the GL backend before mujoco is imported)

DURATIONS = Path(__file__).with_name("durations.json")
"""Seconds each test file took (setup and teardown included) in a measured run of the whole
suite: ``python scripts/test_durations.py JUNIT.xml`` writes it from ``pytest --junitxml``."""


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``-n N --dist loadgroup``, as scripts/test.sh runs it) one worker runs a
    whole file, so a module's fixtures (a trained run, a student) are built once. A file that starts
    a local Ray instance says ``pytestmark = pytest.mark.xdist_group("ray")``: those files share one
    worker, one Ray instance at a time.

    The groups are then put in the order of their measured duration, longest first
    (``tests/durations.json``; a file it does not list counts as its median), so that with
    ``--no-loadscope-reorder`` (scripts/test.sh) the workers start on the long groups and end on
    the short ones: a long file scheduled last keeps one worker busy while the others idle
    (longest-processing-time-first). xdist's default order is by number of tests, which knows
    nothing of their length."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
    seconds = _file_seconds()
    if not seconds:
        return
    typical = statistics.median(seconds.values())
    weight: dict[str, float] = {}
    counted: set[str] = set()
    for item in items:  # a group's weight: the seconds of its files, each file once
        group = item.get_closest_marker("xdist_group").args[0]
        path = item.nodeid.split("::", 1)[0]
        weight[group] = weight.get(group, 0.0)
        if path not in counted:
            counted.add(path)
            weight[group] += seconds.get(path, typical)
    order = {id(item): k for k, item in enumerate(items)}
    items.sort(
        key=lambda it: (-weight[it.get_closest_marker("xdist_group").args[0]], order[id(it)])
    )


def _file_seconds() -> dict[str, float]:
    try:
        return {k: float(v) for k, v in json.loads(DURATIONS.read_text()).items()}
    except (OSError, ValueError, AttributeError):
        return {}
