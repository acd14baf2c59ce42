"""``rmtl sweep``: run a grid of runs (presets x seeds) on Ray Tune, resumable, with one report."""

from __future__ import annotations

from pathlib import Path

from rmtl.commands._args import shipped_sweeps
from rmtl.errors import ConfigError, RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a grid of runs (presets x seeds) on Ray Tune, resumable, with one report",
        description="Run a sweep file's trials (each an ordinary run directory inside the "
        "sweep directory) on a local Ray instance or an existing cluster (--address). "
        "Interrupted (Ctrl-C), it resumes with --resume: finished trials are not rerun, "
        "unfinished ones continue from their checkpoints. --report (also written at the end) "
        "prints the success table over seeds and writes the success-vs-steps figure.",
    )
    p.add_argument(
        "target",
        help=f"sweep file (or a shipped one: {', '.join(shipped_sweeps())}); a sweep "
        "directory with --resume or --report",
    )
    p.add_argument("--address", default=None, help="Ray cluster to join (default: a local one)")
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="parent folder of the sweep directory (default: the sweep file's out_dir)",
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    p.add_argument("--report", action="store_true", help="write the report of a sweep directory")
    p.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        metavar="N",
        help="at most N trials at once in this session (default: the sweep file's "
        "max_concurrent, else as the resources allow); not stored, so a resume may change it",
    )
    p.add_argument(
        "--only",
        default=None,
        metavar="GLOBS",
        help="run only the trials whose names match (comma-separated globs, e.g. "
        "'oracle-*,hard-banded-*'), in the file's order, this session; the rest wait for a "
        "later --resume",
    )


def run(args) -> int:
    from rmtl.sweep.run import run_sweep
    from rmtl.sweep.spec import SPEC_NAME

    if args.report:
        if args.resume:
            raise ConfigError("--report reads a sweep directory; drop --resume")
        target = Path(args.target)
        if not (target / SPEC_NAME).is_file():
            raise RmtlError(f"--report: {target} is not a sweep directory (no {SPEC_NAME})")
        from rmtl.sweep.report import write_report

        paths = write_report(target)
        print(paths["markdown_text"], end="")
        print(f"report: {paths['md']}  figure: {paths['png']}")
        return 0
    if args.out is not None and Path(args.target).is_dir():
        raise ConfigError("--out names where a new sweep goes; a sweep directory stays where it is")
    return run_sweep(
        args.target,
        address=args.address,
        resume=args.resume,
        out=args.out,
        max_concurrent=args.max_concurrent,
        only=args.only,
    )
