"""``rmtl score``: plot the VLM reward along a scripted pick."""

from __future__ import annotations

import json
from pathlib import Path

from rmtl.commands._args import add_config_args
from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "score",
        help="plot the VLM reward along a scripted pick",
        description="Run one scripted pick (approach, align, grasp, lift) and plot per-view VLM "
        "scores, their mean and the shaped reward, with the active micro-task as background bands "
        "and -||g - o|| for reference.",
    )
    add_config_args(p)
    p.add_argument("--episode", choices=["scripted"], default="scripted", help="trajectory source")
    p.add_argument("--seed", type=int, default=0, help="reset seed")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument("--out", default="reward.png", help="output plot (PNG); a .json sits beside it")


def run(args) -> int:
    from rmtl.config.load import load_config
    from rmtl.eval.score import plot_scored_episode, run_scored_episode

    cfg = load_config(args.config, args.overrides)
    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise RmtlError(f"--out {out}: the plot is written as .png")
    out.parent.mkdir(parents=True, exist_ok=True)
    series = run_scored_episode(cfg, args.seed, args.difficulty)
    if cfg.vlm.is_surrogate:
        weights = "PRIVILEGED: embeddings from simulator state, not a VLM"
    elif cfg.vlm.pretrained is None:
        weights = "RANDOM WEIGHTS: curves are meaningless"
    else:
        weights = f"weights: {cfg.vlm.pretrained}"
        if cfg.privileged:  # a student DISTILLED from a PRIVILEGED teacher
            weights += "; a student DISTILLED from a PRIVILEGED teacher"
    title = (
        f"{cfg.vlm.model} ({weights})\nscorer={cfg.scorer.mode}, alpha={cfg.scorer.alpha}, "
        f"{len(cfg.render.views)} views; {cfg.task} scripted expert, seed {args.seed}, "
        f"d={args.difficulty}"
    )
    series["single_prompt"] = cfg.scorer.mode == "single_prompt"
    series["title"] = title
    plot_scored_episode(series, out, title)
    out.with_suffix(".json").write_text(json.dumps(series))
    ok = any(series["success"])
    print(f"wrote {out} and {out.with_suffix('.json')} ({len(series['raw'])} steps, success={ok})")
    return 0
