import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
# One intra-op thread per test process (and the rmtl processes tests start): the tests' nets are
# small, and two pytest-xdist workers on two cores with torch's default of a thread per core spin
# against each other (a SAC toy test: 64 s with the default, 10 s with one thread, machine loaded).
os.environ.setdefault("OMP_NUM_THREADS", "1")

import rmtl  # noqa: E402,F401  (sets the GL backend before mujoco is imported)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``-n N --dist loadgroup``, as scripts/test.sh runs it) one worker runs a
    whole file, so a module's fixtures (a trained run, a student) are built once. A file that starts
    a local Ray instance says ``pytestmark = pytest.mark.xdist_group("ray")``: those files share one
    worker, one Ray instance at a time."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
