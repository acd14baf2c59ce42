"""Package layering: envs at the bottom, run machinery below training and evaluation, no train
<-> eval cycle, and no task fact outside ``rmtl.tasks``."""

from __future__ import annotations

import ast
import collections
from pathlib import Path

import rmtl

SRC = Path(rmtl.__file__).parent


def _deps() -> dict[str, set[str]]:
    deps: dict[str, set[str]] = collections.defaultdict(set)
    for f in SRC.rglob("*.py"):
        pkg = f.relative_to(SRC).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(f.read_text())):  # lazy imports inside functions too
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rmtl."):
                deps[pkg].add(node.module.split(".")[1])
    return deps


def test_eval_and_run_never_import_train():
    d = _deps()
    assert "train" not in d["eval"], d["eval"]
    assert "train" not in d["run"] and "eval" not in d["run"], d["run"]


def _is_env_adapter(f: Path) -> bool:
    """A task's env class module (``rmtl/tasks/*_env.py``): the engine side of a task."""
    return f.parent == SRC / "tasks" and f.stem.endswith("_env")


def _module_deps(pkg: str, adapters: bool = True) -> set[str]:
    """The rmtl modules (``rmtl.a.b``) that the modules of room ``pkg`` import (without the
    tasks' env adapters when ``adapters`` is False)."""
    out = set()
    for f in (SRC / pkg).rglob("*.py"):
        if not adapters and _is_env_adapter(f):
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rmtl."):
                out.add(node.module)
    return out


def test_envs_import_nothing_above_them_but_the_task_vocabulary():
    """``rmtl.envs`` is the engine at the bottom: rewards, phases... are built on it, and of the
    tasks it reads only their vocabulary (the types a task is written in)."""
    got = {m for m in _module_deps("envs") if m.split(".")[1] not in ("envs", "errors")}
    assert got <= {"rmtl.tasks.vocab"}, sorted(got)


def test_tasks_import_no_engine_and_the_vocabulary_imports_nothing():
    got = {m.split(".")[1] for m in _module_deps("tasks", adapters=False)}
    assert got <= {"tasks", "errors"}, sorted(got)
    vocab = ast.parse((SRC / "tasks" / "vocab.py").read_text())
    assert not [
        n
        for n in ast.walk(vocab)
        if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("rmtl")
    ]


def test_task_env_adapters_sit_on_the_engine_contract_and_no_task_imports_one():
    """A task of another robot brings its env class in ``rmtl/tasks/NAME_env.py``: it builds on
    the engine's contract (``rmtl.envs.task_env``) and its own task's facts; the specs name it by
    path (``TaskSpec.env``), so importing a task loads no engine."""
    adapters = [f for f in (SRC / "tasks").glob("*_env.py")]
    assert adapters, "the kitchen's env adapter is gone: the scan would check nothing"
    for f in adapters:
        mods = {
            n.module
            for n in ast.walk(ast.parse(f.read_text()))
            if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("rmtl.")
        }
        engine = {m for m in mods if m.split(".")[1] == "envs"}
        assert engine <= {"rmtl.envs.task_env"}, (f.name, sorted(engine))
        assert {m.split(".")[1] for m in mods} <= {"envs", "tasks", "errors"}, (f.name, mods)
    names = {f"rmtl.tasks.{f.stem}" for f in adapters}
    for f in (SRC / "tasks").glob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.ImportFrom) and n.module in names:
                raise AssertionError(f"{f.name} imports the env adapter {n.module}")
            if isinstance(n, ast.ImportFrom) and n.module == "rmtl.tasks":
                assert not {a.name for a in n.names} & {m.split(".")[-1] for m in names}


def _task_facts(tree: ast.AST) -> list[str]:
    """Observation indices (integer slices, ``slice(...)``), micro-task counts (an ``n_phases``
    default, the old module constants) written in a module."""
    found = []
    old = {"N_PHASES", "PHASE_NAMES", "OBS_DIM", "APPROACH", "ALIGN", "GRASP", "GRIP_POS"}
    old |= {"OBJECT_POS", "OBJECT_REL_POS", "FINGERS", "SUCCESS_DISTANCE", "CENTRE_TOL"}
    for node in ast.walk(tree):
        line = getattr(node, "lineno", "?")
        if isinstance(node, ast.Slice):
            ends = (node.lower, node.upper)
            if all(isinstance(e, ast.Constant) and isinstance(e.value, int) for e in ends):
                found.append(f"line {line}: slice {node.lower.value}:{node.upper.value}")
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "slice":
            found.append(f"line {line}: slice(...)")
        if isinstance(node, ast.Name) and node.id in old:
            found.append(f"line {line}: {node.id}")
        if isinstance(node, ast.arguments):
            args = node.args[len(node.args) - len(node.defaults) :]
            for a, d in zip([*args, *node.kwonlyargs], [*node.defaults, *node.kw_defaults]):
                named = a.arg in ("n_phases", "obs_dim", "bins")
                if (
                    named
                    and isinstance(d, ast.Constant | ast.Tuple)
                    and getattr(d, "value", 0) is not None
                ):
                    found.append(f"line {line}: default {a.arg}")
    return found


def test_no_task_fact_outside_tasks():
    """Every observation index, micro-task count and rule threshold lives in ``rmtl.tasks``."""
    bad = {}
    for f in SRC.rglob("*.py"):
        rel = f.relative_to(SRC)
        if rel.parts[0] == "tasks":
            continue
        facts = _task_facts(ast.parse(f.read_text()))
        if facts:
            bad[str(rel)] = facts
    assert not bad, bad


def test_the_fact_scan_finds_facts():
    """The scan above can fail: it flags each kind of fact it looks for."""
    src = "x = s[..., 6:9]\ny = slice(0, 3)\nk = N_PHASES\ndef f(n_phases=3): ...\n"
    assert len(_task_facts(ast.parse(src))) == 4


def _silent_task_defaults(tree: ast.AST) -> list[str]:
    """``get_task()`` with no name: the default task where a caller forgot to pass one."""
    return [
        f"line {node.lineno}: get_task()"
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and getattr(node.func, "id", getattr(node.func, "attr", None)) == "get_task"
        and not node.args
        and not node.keywords
    ]


def test_no_constructor_falls_back_to_a_default_task():
    """A selector, reward term or surrogate built without its task is an error, never a silent
    ``fetch_lift`` (on pick-and-place that gave wrong numbers instead of an error)."""
    bad = {}
    for f in SRC.rglob("*.py"):
        rel = f.relative_to(SRC)
        if rel.parts[0] == "tasks":
            continue
        found = _silent_task_defaults(ast.parse(f.read_text()))
        if found:
            bad[str(rel)] = found
    assert not bad, bad
    assert len(_silent_task_defaults(ast.parse("t = get_task()\nu = tasks.get_task()\n"))) == 2
    import pytest

    from rmtl.phases.rule import RuleSelector
    from rmtl.rewards.terms import OracleTerm

    for build in (lambda: RuleSelector(None), lambda: OracleTerm(None)):
        with pytest.raises(TypeError, match="task"):
            build()


def _module_graph() -> dict[str, set[str]]:
    """Module -> the rmtl modules it imports (lazy imports inside functions too)."""
    mods = {}
    for f in SRC.rglob("*.py"):
        parts = ("rmtl", *f.relative_to(SRC).with_suffix("").parts)
        mods[".".join(p for p in parts if p != "__init__")] = f
    g: dict[str, set[str]] = {m: set() for m in mods}
    for name, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module in mods:
                g[name].add(node.module)
                g[name] |= {f"{node.module}.{a.name}" for a in node.names} & set(mods)
    return g


def _cycles(g: dict[str, set[str]]) -> list[set[str]]:
    """The import circles (strongly connected groups of two or more modules)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    found = _cycles(_module_graph())
    assert not found, [sorted(c) for c in found]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]


def test_commands_sit_on_top_and_domain_modules_define_none():
    """``rmtl.commands`` (parse, call, print) is the top room: only ``rmtl.cli`` imports it, and
    no domain module defines a ``*_command`` function or builds a subcommand's parser."""
    for f in SRC.rglob("*.py"):
        rel = f.relative_to(SRC)
        tree = ast.parse(f.read_text())
        if rel.parts[0] not in ("commands", "cli.py"):
            mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
            assert not any(m.startswith("rmtl.commands") for m in mods), rel
            defs = [n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)]
            assert not [d for d in defs if d.endswith("_command")], (rel, defs)
            assert "add_parser(" not in f.read_text(), rel
    from rmtl.commands import COMMANDS, command

    for name in COMMANDS:
        mod = command(name)
        assert callable(mod.add_parser) and callable(mod.run), name


def test_domain_modules_never_print():
    """Only the commands (and ``rmtl.cli``) print; the domain rooms hand their status lines to
    ``rmtl.run.logs.say``, whose sink a library user can redirect."""
    found = []
    for f in SRC.rglob("*.py"):
        rel = f.relative_to(SRC)
        if rel.parts[0] == "commands" or rel.as_posix() in ("cli.py", "run/logs.py"):
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Call):
                fn = node.func
                name = getattr(fn, "id", None) or getattr(fn, "attr", None)
                if name == "print" or (name == "write" and getattr(fn.value, "id", "") == "tqdm"):
                    found.append(f"{rel}:{node.lineno}")
    assert not found, found


def test_say_goes_to_the_sink_a_library_user_sets(capsys):
    from rmtl.run import logs

    got = []
    old = logs.set_sink(lambda msg, out, end: got.append((msg, out)))
    try:
        logs.say("a status line")
        logs.say("a report", out=True)
    finally:
        logs.set_sink(old)
    assert got == [("a status line", False), ("a report", True)]
    assert capsys.readouterr() == ("", "")
    logs.say("back on the terminal")
    assert capsys.readouterr().err == "back on the terminal\n"


def test_the_task_seam_has_no_any():
    """Every field of a TaskSpec is typed by the task vocabulary (a type or a Protocol of the
    function's shape), never ``Any``."""
    import dataclasses

    from rmtl.tasks import base

    records = [base.TaskSpec, *base._RECORDS.values()]
    assert {f.name for f in dataclasses.fields(base.TaskSpec)} >= set(base._RECORDS)
    loose = [
        f"{r.__name__}.{f.name}"
        for r in records
        for f in dataclasses.fields(r)
        if "Any" in str(f.type) or "Callable" in str(f.type)
    ]
    assert not loose, loose
    assert "Any" not in (SRC / "tasks" / "vocab.py").read_text()
    assert "Any" not in (SRC / "tasks" / "base.py").read_text()
