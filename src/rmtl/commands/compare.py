"""``rmtl compare``: the comparison table: several runs on the same paired seeds."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="the comparison table: several runs on the same paired seeds",
        description="Evaluate runs (RUN_DIR or checkpoint; RUN@rule or RUN@manager for another "
        "selector over the same worker) on the same paired seeds; write compare.json, "
        "compare.md and compare.png (success with 95% CI, reached/grasped/lifted, steps, "
        "micro-task shares, agreement with the rule).",
    )
    p.add_argument(
        "runs",
        nargs="*",
        metavar="RUN",
        help="run directories or checkpoints; RUN@STEP (e.g. RUN@560k) takes the checkpoint at "
        "that env step, RUN@rule / RUN@manager (or RUN@STEP@rule) another selector",
    )
    p.add_argument(
        "--sweep",
        default=None,
        metavar="SWEEP_DIR",
        help="instead of RUNs: every finished Stage-2 trial of a sweep, as its manager, the same "
        "worker under the rule and its Stage-1 worker under the rule, and a table per group over "
        "training seeds (the choice's and fine-tuning's points); files are reused on a rerun",
    )
    p.add_argument("--episodes", type=int, default=1000, help="paired-seed episodes per run")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i uses seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument("--n-envs", type=int, default=8, help="parallel evaluation envs")
    p.add_argument("--out", default="compare", help="output folder")


def _compare_runs(args) -> int:
    """``rmtl compare RUN ...`` (``--sweep``: :func:`_compare_sweep`)."""
    from rmtl.eval.compare import check_args, compare, markdown, plot

    out = check_args(args)
    if not args.runs:
        raise RmtlError("give the RUNs to compare (or --sweep SWEEP_DIR)")
    rows = compare(
        args.runs,
        args.episodes,
        args.seed,
        args.difficulty,
        args.n_envs,
        warn=lambda m: print(f"rmtl compare: {m}", file=sys.stderr),
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(rows, indent=1))
    md = markdown(rows)
    (out / "compare.md").write_text(md)
    plot(rows, out / "compare.png")
    print(md, end="")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'}, {out / 'compare.png'}")
    return 0


def _compare_sweep(args) -> int:
    """``rmtl compare --sweep SWEEP_DIR``: Stage 2 over every trial of a sweep."""
    from rmtl.errors import RmtlError
    from rmtl.eval.compare import check_args
    from rmtl.sweep.stage2_compare import compare_sweep

    out = check_args(args)
    if args.runs:
        raise RmtlError("--sweep compares a sweep's trials: give no RUNs with it")
    md = compare_sweep(
        Path(args.sweep), out, args.episodes, args.seed, args.difficulty, args.n_envs
    )
    print(md, end="")
    print(f"wrote {out / 'stage2_seeds.md'}, {out / 'stage2_seeds.json'}")
    return 0


def run(args) -> int:
    if args.sweep is not None:  # Stage 2 over a sweep's trials
        return _compare_sweep(args)
    return _compare_runs(args)
