import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import rmtl  # noqa: E402,F401  (sets the GL backend before mujoco is imported)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``-n N --dist loadgroup``, as scripts/test.sh runs it) one worker runs a
    whole file, so a module's fixtures (a trained run, a student) are built once. A file that starts
    a local Ray instance says ``pytestmark = pytest.mark.xdist_group("ray")``: those files share one
    worker, one Ray instance at a time."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
