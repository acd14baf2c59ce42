"""``rmtl reward-report``: measure whether a VLM reward is learnable (VOC, AUROC, ranking, clipping)."""

from __future__ import annotations

from pathlib import Path

from rmtl.commands._args import add_config_args
from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reward-report",
        help="measure whether a VLM reward is learnable (VOC, AUROC, ranking, clipping)",
        description="Roll out scripted expert, failed and time-reversed episodes through the "
        "training reward path, embed their frames once, and report per micro-task reward-quality "
        "metrics with 95% bootstrap intervals for the config and for one-factor variants "
        "(single prompt, wide_view only, alpha 0..1, each shaping mode). Writes report.json, "
        "report.md and the alpha / multi-view figures.",
    )
    add_config_args(p)
    p.add_argument("--episodes", type=int, default=20, help="expert episodes (as many failed)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i: seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument(
        "--variants",
        default=None,
        help="comma-separated variant names (default: all; e.g. base,single_prompt,alpha=0.5)",
    )
    p.add_argument("--alphas", default=None, help="alphas of the sweep (default 0,0.1,...,1)")
    p.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples (0: none)")
    p.add_argument(
        "--recorded",
        default=None,
        metavar="DIR",
        help="report on recorded episodes in DIR (NAME.npz, or NAME[.VIEW].mp4 + NAME.json; "
        "docs/recorded_episodes.md) instead of simulating the task's; the config gives the "
        "model, prompts and shaping",
    )
    p.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="a trained Stage-1 run (or RUN@STEP) plays the expert episodes in the scripted "
        "expert's place: the reward judged on the states that policy visits",
    )
    p.add_argument(
        "--save-episodes",
        default=None,
        metavar="DIR",
        help="also write the simulated episodes (frames, micro-tasks, progress) to DIR in the "
        "recorded format",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bars (as --set run.progress=false)"
    )


def run(args) -> int:
    from rmtl.config.load import load_config
    from rmtl.eval.report import ALPHAS, format_ci, pick_variants, reward_report, variants_for

    if args.episodes < 1:
        raise RmtlError(f"--episodes must be at least 1, got {args.episodes}")
    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    try:
        alphas = tuple(float(a) for a in args.alphas.split(",")) if args.alphas else ALPHAS
    except ValueError:
        raise RmtlError(f"--alphas {args.alphas!r}: expected comma-separated numbers") from None
    bad = [a for a in alphas if not 0.0 <= a <= 1.0]
    if bad:
        raise RmtlError(f"--alphas: alpha must be in [0, 1], got {bad}")
    if args.bootstrap < 0:
        raise RmtlError("--bootstrap must be >= 0")
    cfg = load_config(args.config, args.overrides)
    names = [n.strip() for n in args.variants.split(",") if n.strip()] if args.variants else None
    if names:  # fail before any rollout
        pick_variants(variants_for(cfg, alphas), names)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RmtlError(f"--out {out}: exists and is not a folder")
    recorded = Path(args.recorded) if args.recorded else None
    save = Path(args.save_episodes) if args.save_episodes else None
    if recorded is not None and save is not None:
        raise RmtlError(
            "--save-episodes writes simulated episodes; --recorded reads them: not both"
        )
    if recorded is not None and args.policy:
        raise RmtlError("--policy plays simulated episodes; --recorded reads them: not both")
    rep = reward_report(
        cfg,
        args.episodes,
        out,
        args.seed,
        args.difficulty,
        names,
        alphas,
        args.bootstrap,
        recorded=recorded,
        save_episodes=save,
        policy=args.policy,
        progress_bar=not args.no_progress and cfg.run.progress,
    )
    b = rep["variants"]["base"]
    vocs = ", ".join(f"{k} {format_ci(v)}" for k, v in b["voc"].items() if k != "overall")
    print(f"{rep['label']}")
    print(f"base variant VOC: {vocs}; shaped VOC {format_ci(b['voc_shaped']['overall'])}")
    print(
        f"clipped fraction {b['clipped_fraction']:.3f}; switch Δ shaped "
        f"{format_ci(b['switch_change_shaped'])}; success>failure {format_ci(b['pairwise_success_vs_failure'])}"
        f" (scores shuffled within micro-tasks: {format_ci(b['control']['pairwise_success_vs_failure'])})"
    )
    print(
        f"wrote {out / 'report.md'}, {out / 'report.json'} and {len(rep['figures'])} figures "
        f"({rep['wall_s']:.1f} s)"
    )
    return 0
