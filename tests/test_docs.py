"""The docs work as written: every ``rmtl`` command in README.md and docs/*.md parses with the
CLI, every preset it names loads with its ``--set`` overrides, every shipped sweep and task it
names exists, and every repository path the docs point at is there. (Commands that need a
trained run are checked as far as that goes without one.)"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from rmtl.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# a placeholder the reader fills in: RUN_DIR, PRESET, DIR, N, SWEEP.yaml, KEY=VALUE, ...
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*(\.yaml)?(@[A-Za-z0-9_]+)?(=[A-Z]+)?$|^\.\.\.$|^…$")
# The README's worked example registers its task in the user's own code: not a shipped one.
_USER_TASKS = ("task=touch", "rmtl tasks touch")


def doc_commands() -> list[tuple[str, str]]:
    out = []
    for f in DOCS:
        text = f.read_text()
        for block in re.findall(r"```(?:bash|sh)?\n(.*?)```", text, re.S):
            for line in block.splitlines():
                line = line.split("  #")[0].strip()
                if line.startswith("rmtl "):
                    out.append((f.name, line))
        for span in re.findall(r"`(rmtl [^`]+)`", text):
            out.append((f.name, " ".join(span.split())))
    return out


def argv_of(command: str) -> list[str] | None:
    """The command's arguments with optional ``[...]`` parts dropped and ``a|b`` choices taken
    as their first; None if it holds something no shell would run (an ellipsis in a value)."""
    text = command.replace("\\|", "|")
    while re.search(r"\[[^\[\]]*\]", text):
        text = re.sub(r"\[[^\[\]]*\]", "", text)
    text = re.sub(r"(\S+?)\|\S+", r"\1", text)
    return shlex.split(text)[1:]


def fill(argv: list[str]) -> tuple[list[str], bool]:
    """Placeholders replaced by dummies; whether the config positional was a placeholder."""
    out, placeholder_config = [], False
    for i, a in enumerate(argv):
        if _PLACEHOLDER.match(a):
            if i == 1 and argv[0] in ("train", "config", "score", "reward-report"):
                placeholder_config = True
            out.append({"PRESET": "oracle", "N": "1"}.get(a, "x"))
        else:
            out.append(a)
    return out, placeholder_config


def parser_takes_value(parser, argv: list[str]) -> bool:
    sub = parser._subparsers._group_actions[0].choices[argv[0]]  # noqa: SLF001
    for action in sub._actions:  # noqa: SLF001
        if argv[-1] in action.option_strings:
            return action.nargs is None or action.nargs not in (0, "?")
    return False


COMMANDS = doc_commands()


def test_the_docs_have_commands_to_check():
    assert len(COMMANDS) > 40
    assert argv_of("rmtl eval R --selector run\\|rule [--json out.json]") == [
        "eval",
        "R",
        "--selector",
        "run",
    ]


@pytest.mark.parametrize("doc, command", COMMANDS, ids=[f"{d}:{c[:60]}" for d, c in COMMANDS])
def test_a_documented_command_works_as_written(doc, command):
    check(doc, command)


@pytest.mark.parametrize(
    "command",
    [
        "rmtl trian oracle",  # no such command
        "rmtl eval RUN --epsiodes 10",  # no such flag
        "rmtl reward-report surrogate --episodes 20",  # --out is required
        "rmtl train oracle --set ppo.nope=1",  # no such key
        "rmtl train oracle --set stage2.freeze_steps=1e9",  # not an integer
        "rmtl config no_such_preset",
        "rmtl sweep no_such_sweep",
        "rmtl tasks no_such_task",
    ],
)
def test_the_check_catches_drift(command):
    from rmtl.errors import RmtlError
    from rmtl.tasks import UnknownTaskError

    caught = (AssertionError, pytest.fail.Exception, RmtlError, UnknownTaskError, SystemExit)
    with pytest.raises(caught):
        check("test", command)


def check(doc: str, command: str) -> None:
    from rmtl.config.load import load_config

    argv = argv_of(command)
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices  # noqa: SLF001 - argparse has no API
    assert argv and argv[0] in sub, f"{doc}: unknown command in `{command}`"
    if len(argv) == 1:
        return  # a bare command name in prose
    filled, placeholder_config = fill(argv)
    if filled[-1].startswith("--") and parser_takes_value(parser, filled):
        filled.append("x")  # prose naming a flag (`rmtl train --resume`), not a whole command
    try:
        args = parser.parse_args(filled)
    except SystemExit:
        pytest.fail(f"{doc}: `{command}` does not parse ({filled})")
    if any(t in command for t in _USER_TASKS):
        return
    if args.command in ("train", "config", "score", "reward-report") and not placeholder_config:
        if getattr(args, "resume", None):
            return
        load_config(args.config, args.overrides)  # the preset and every --set key as written
    elif args.command == "sweep" and not _PLACEHOLDER.match(argv[1]) and not args.resume:
        if not args.report and not Path(args.target).suffix:
            from rmtl.sweep.spec import load_sweep

            load_sweep(args.target)
    elif args.command == "tasks" and args.name and args.name != "x":
        from rmtl.tasks import get_task

        get_task(args.name)


_PATH = re.compile(r"(?<![\w/.])((?:bench|scripts|docs|src|tests)/[\w./*-]+)")


def test_every_repository_path_in_the_docs_exists():
    missing = []
    for f in DOCS:
        for m in _PATH.finditer(f.read_text()):
            rel = m.group(1).rstrip(".,;:)")
            found = list(ROOT.glob(rel)) if "*" in rel else [ROOT / rel]
            if not found or not all(p.exists() for p in found):
                missing.append(f"{f.name}: {rel}")
    assert not missing, missing


def _own_task_module() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("### RMTL on your own task", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_the_readmes_own_task_runs_as_written_through_the_cli(tmp_path):
    """The README's module, written to a file and named in RMTL_TASKS: `rmtl tasks`, a tiny
    `rmtl train` (env workers in subprocesses: they import it too), `rmtl eval` of that run and
    `rmtl reward-report` on it, each as a user would type it. Without RMTL_TASKS, one line that
    names the module the run recorded."""
    import json
    import os
    import subprocess
    import sys

    mod = tmp_path / "my_tasks.py"
    mod.write_text(_own_task_module())
    env = dict(os.environ, RMTL_TASKS=str(mod), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))

    def rmtl(*args, environ=env):
        r = subprocess.run(
            [sys.executable, "-m", "rmtl.cli", *args],
            capture_output=True,
            text=True,
            env=environ,
            timeout=600,
            cwd=tmp_path,
        )
        return r.returncode, r.stdout + r.stderr

    rc, out = rmtl("tasks", "touch")
    assert rc == 0 and "touch the cube" in out, out[-2000:]
    tiny = ["env.n_envs=2", "env.vec_env=subproc", "ppo.n_steps=40", "ppo.batch_size=40"]
    tiny += ["ppo.n_epochs=1", "run.total_steps=160", "eval.every_steps=80", "eval.episodes=2"]
    tiny += ["eval.n_envs=2", "run.progress=false", f"run.out_dir={tmp_path}", "run.name=run"]
    rc, out = rmtl("train", "oracle", "--set", "task=touch", *sum((["--set", o] for o in tiny), []))
    assert rc == 0 and "finished at" in out, out[-3000:]
    rc, out = rmtl("eval", str(tmp_path / "run"), "--episodes", "2", "--n-envs", "2")
    assert rc == 0 and "success" in out, out[-2000:]
    rc, out = rmtl(
        "reward-report", "surrogate", "--set", "task=touch", "--episodes", "2",
        "--bootstrap", "0", "--out", str(tmp_path / "rep"),
    )  # fmt: skip
    assert rc == 0 and (tmp_path / "rep" / "report.md").is_file(), out[-2000:]
    bare = {k: v for k, v in env.items() if k != "RMTL_TASKS"}
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["task_module"] == str(mod.resolve())
    # without RMTL_TASKS: one line naming the module the run recorded (never imported by rmtl)
    rc, out = rmtl("eval", str(tmp_path / "run"), "--episodes", "2", environ=bare)
    assert rc == 2 and f"RMTL_TASKS={mod.resolve()}" in out, out[-2000:]
    assert "Traceback" not in out and len(out.strip().splitlines()) == 1
    rc, out = rmtl("tasks", "touch", environ=bare)
    assert rc == 2 and "unknown task 'touch'" in out and "RMTL_TASKS" in out, out[-2000:]
    broken = tmp_path / "broken.py"
    broken.write_text("import no_such_module_here\n")
    rc, out = rmtl("tasks", environ={**bare, "RMTL_TASKS": str(broken)})
    assert rc == 2 and "RMTL_TASKS" in out and "ModuleNotFoundError" in out, out[-2000:]
    assert len(out.strip().splitlines()) == 1
