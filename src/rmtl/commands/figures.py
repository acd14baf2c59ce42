"""``rmtl figures``: every data figure of the paper from runs, sweeps, compare and report folders."""

from __future__ import annotations

from pathlib import Path

from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "figures",
        help="every data figure of the paper from runs, sweeps, compare and report folders",
        description="Find run directories (in sweeps too), rmtl compare folders and reward "
        "reports under the given paths and write, each as PNG + CSV/JSON: success vs env steps "
        "with a band over seeds, the reverse-curriculum progression, the behaviour bars, the "
        "alpha figures, and (from a VLM-reward run's policy) the per-view snapshot and the "
        "multi-view story on two evaluation rollouts. figures.md lists what came from where.",
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="run/sweep/compare/report folders")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--story",
        default=None,
        metavar="RUN",
        help="the run whose policy the snapshot and story roll out (default: the first "
        "micro-task VLM run found)",
    )
    p.add_argument(
        "--story-episodes",
        type=int,
        default=10,
        help="paired-seed rollouts at most, to find one success and one failure",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first rollout")


def run(args) -> int:
    from rmtl.eval.figures import make_figures

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RmtlError(f"--out {out}: exists and is not a folder")
    if args.story_episodes < 1:
        raise RmtlError("--story-episodes must be >= 1")
    files = make_figures(
        [Path(p) for p in args.paths],
        out,
        story=Path(args.story) if args.story else None,
        story_episodes=args.story_episodes,
        seed=args.seed,
    )
    print(f"wrote {len(files)} files into {out} (list: {out / 'figures.md'})")
    return 0
