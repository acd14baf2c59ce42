"""The ``rmtl`` command line.

Subcommands: ``tasks`` (the tasks, their micro-tasks, prompts, rule and success), ``render``
(look at the cameras and the visual domain), ``score`` (the VLM reward along a scripted episode),
``train`` (Stage 1; Stage 2 with ``--worker``), ``eval`` (paired-seed evaluation), ``compare``
(the 4-way table), ``sweep`` (a grid of runs on Ray Tune), ``config`` (print a resolved preset).
Each command is a module of ``rmtl.commands`` (its parser piece and ``run``); this module holds
``main``. A bad argument or config value is one line on stderr and exit code 2; a write the filesystem
refuses (full disk, read-only mount, permissions) is one line naming the path and exit code 1.
"""

from __future__ import annotations

import argparse
import sys

from rmtl.commands import COMMANDS, command
from rmtl.errors import ClusterError, FilesystemError, RmtlError, ScorerError

EXIT_USAGE = 2
EXIT_FILESYSTEM = 1  # the disk or the filesystem refused a write (full, read-only, permission)
# exit 1: the environment (disk, scorer, cluster), not the input
ENVIRONMENT_ERRORS = (FilesystemError, ScorerError, ClusterError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    """Every option's help ends with its default, unless it already says it or has none."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for sp in [parser, *(c for a in subs for c in a.choices.values())]:
        for a in sp._actions:
            d = a.default
            if a.help in (None, argparse.SUPPRESS) or isinstance(a, argparse._HelpAction):
                continue
            if d is None or d is False or d is argparse.SUPPRESS or d == []:
                continue
            if "default" not in a.help:
                a.help += " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rmtl",
        description="RMTL: RL for manipulation with per-micro-task, multi-view VLM rewards.",
    )
    from rmtl import __version__

    parser.add_argument("--version", action="version", version=f"rmtl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        command(name).add_parser(sub)
    _show_defaults(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return command(args.command).run(args)
    except RmtlError as exc:
        print(f"rmtl {args.command}: error: {exc}", file=sys.stderr)
        # a disk that refused a write or a scorer that failed mid-run: the environment, not the
        # command line (the run keeps its last checkpoint)
        return EXIT_FILESYSTEM if isinstance(exc, ENVIRONMENT_ERRORS) else EXIT_USAGE
    except OSError as exc:  # a full disk, a read-only mount, a missing permission
        from rmtl.run.fs import describe_os_error

        line = describe_os_error(exc)
        if line is None:
            raise
        print(f"rmtl {args.command}: error: {line}", file=sys.stderr)
        return EXIT_FILESYSTEM
    except KeyboardInterrupt as exc:  # a SetupInterrupted says what it stopped and what is kept
        print(str(exc) or f"rmtl {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:  # the checkpoints an eval/compare held for reading (rotation waits for them)
        ck = sys.modules.get("rmtl.run.checkpoint")
        if ck is not None:
            ck.release_reads()
    return 0


if __name__ == "__main__":
    sys.exit(main())
