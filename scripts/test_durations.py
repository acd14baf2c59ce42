"""Write tests/durations.json (seconds per test file) from a pytest JUnit XML report.

    .venv/bin/python -m pytest -n 2 --dist loadgroup --junitxml=/tmp/junit.xml
    .venv/bin/python scripts/test_durations.py /tmp/junit.xml

tests/conftest.py orders the test groups by these seconds, longest first, so that the xdist
workers end together. A testcase's time in the report is its setup, call and teardown (pytest's
default ``junit_duration_report = total``), so a module fixture counts in its file.
"""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def file_of(classname: str) -> str:
    """``tests.sweep.test_x`` or ``tests.sweep.test_x.TestClass`` -> ``tests/sweep/test_x.py``."""
    parts = classname.split(".")
    for n in range(len(parts), 0, -1):
        path = "/".join(parts[:n]) + ".py"
        if (ROOT / path).is_file():
            return path
    return "/".join(parts) + ".py"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("junit", help="a report written by pytest --junitxml")
    ap.add_argument("--out", default=str(ROOT / "tests" / "durations.json"))
    a = ap.parse_args(argv)
    seconds: dict[str, float] = {}
    for case in ET.parse(a.junit).getroot().iter("testcase"):
        path = file_of(case.get("classname", ""))
        seconds[path] = seconds.get(path, 0.0) + float(case.get("time", 0.0))
    ordered = dict(sorted(((k, round(v, 1)) for k, v in seconds.items()), key=lambda kv: -kv[1]))
    Path(a.out).write_text(json.dumps(ordered, indent=1) + "\n")
    print(f"{len(ordered)} files, {sum(ordered.values()):.0f} s in all -> {a.out}")
    return ordered


if __name__ == "__main__":
    main()
