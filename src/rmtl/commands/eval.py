"""``rmtl eval``: evaluate a checkpoint on paired seeds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="evaluate a checkpoint on paired seeds",
        description="Paired-seed evaluation: episode i gets the same initial state for every "
        "policy evaluated. Prints success with a 95% interval and the behaviour breakdown.",
    )
    p.add_argument(
        "target",
        help="run directory or checkpoint folder; RUN@STEP (e.g. RUN@560k) takes the run's "
        "checkpoint at that env step",
    )
    p.add_argument("--episodes", type=int, default=1000, help="number of episodes")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i uses seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument(
        "--selector",
        choices=["run", "rule", "manager"],
        default="run",
        help="micro-task selector: the run's own (default; a Stage-2 run's manager), the "
        "distance rule, or the run's manager (an error for a rule run)",
    )
    p.add_argument("--n-envs", type=int, default=8, help="parallel evaluation envs")
    p.add_argument(
        "--deterministic",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="use the policy mean",
    )
    p.add_argument("--json", dest="json_out", default=None, help="write results to this JSON file")
    p.add_argument(
        "--video", type=int, default=0, metavar="N", help="also write a GIF of the first N episodes"
    )


def run(args) -> int:
    from rmtl.eval.evaluate import evaluate, pick_selector
    from rmtl.run.checkpoint import at_step, load_checkpoint_for_eval

    if args.episodes < 1:
        raise RmtlError("--episodes must be >= 1")
    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    if args.n_envs < 1:
        raise RmtlError(f"--n-envs must be at least 1, got {args.n_envs}")
    if args.json_out:  # fail now, not after the whole evaluation ran
        if Path(args.json_out).expanduser().is_dir():
            raise RmtlError(f"--json {args.json_out}: a folder; give a file name (e.g. eval.json)")
        parent = Path(args.json_out).expanduser().resolve().parent
        if not parent.is_dir():
            raise RmtlError(f"--json {args.json_out}: folder {parent} does not exist")
    if args.video is not None and args.video < 0:
        raise RmtlError(f"--video must be >= 0 (episodes to record), got {args.video}")
    # RUN@STEP (e.g. RUN@560k): the run's checkpoint at that env step, as compare and --worker take
    cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(
        at_step(args.target), warn=lambda m: print(f"rmtl eval: {m}", file=sys.stderr)
    )
    selector = pick_selector(cfg, ckpt, args.selector)
    result, frames = evaluate(
        model,
        cfg,
        obs_rms,
        episodes=args.episodes,
        seed=args.seed,
        difficulty=args.difficulty,
        n_envs=args.n_envs,
        deterministic=args.deterministic,
        record_frames=args.video,
        progress=True,
        selector=selector,
    )
    d = result.to_dict()
    d["checkpoint"] = str(ckpt)
    d["privileged_reward"] = cfg.privileged
    lo, hi = result.ci95
    label = cfg.reward_tag
    print(f"checkpoint {ckpt}{label}")
    print(
        f"success {result.success_rate:.3f} (95% CI {lo:.3f}-{hi:.3f}) over {result.episodes} "
        f"paired-seed episodes (seeds {args.seed}..{args.seed + result.episodes - 1}, d={args.difficulty})"
    )
    print(
        "  ".join(f"{k} {v:.3f}" for k, v in result.outcome_rates.items())
        + f"  mean steps to success {result.mean_steps_to_success}"
    )
    if getattr(selector, "stateful", False):
        print(f"selector {result.selector}: agreement with the rule {result.agreement:.3f}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(d, indent=2))
        print(f"wrote {args.json_out}")
    if args.video and frames:
        import imageio.v2 as imageio

        out = Path(args.json_out or "eval").with_suffix(".gif")
        imageio.mimwrite(out, frames, duration=0.08, loop=0)
        print(f"wrote {out}")
    return 0
