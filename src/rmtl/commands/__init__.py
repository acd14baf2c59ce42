"""The ``rmtl`` commands: one module per command, each with ``add_parser(sub)`` (its piece of the
command line) and ``run(args) -> int`` (parse, call the domain functions, print). ``rmtl.cli``
keeps ``main``: the parser, the dispatch and the one-line error handling."""

from __future__ import annotations

import importlib
from types import ModuleType

# command name -> module, in the order ``rmtl --help`` lists them
COMMANDS = {
    "tasks": "tasks",
    "render": "render",
    "score": "score",
    "reward-report": "reward_report",
    "distill": "distill",
    "train": "train",
    "eval": "eval",
    "compare": "compare",
    "figures": "figures",
    "reproduce": "reproduce",
    "sweep": "sweep",
    "config": "config",
}


def command(name: str) -> ModuleType:
    """The module of command ``name``."""
    return importlib.import_module(f"rmtl.commands.{COMMANDS[name]}")
