"""``rmtl train``: train a Stage-1 worker (rule selector), or with --worker a Stage-2 manager."""

from __future__ import annotations

import sys
from pathlib import Path

from rmtl.commands._args import add_config_args
from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a Stage-1 worker (rule selector), or with --worker a Stage-2 manager",
        description="Stage 1: PPO worker with the distance-rule selector, VLM (or baseline) "
        "reward, reverse curriculum, periodic evaluation and checkpoints. Stage 2 "
        "(`rmtl train stage2 --worker RUN_DIR`): a learned micro-task manager over that worker "
        "(BC warm start from the rule, then REINFORCE; the worker's actor frozen at first).",
    )
    add_config_args(p)
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        default=None,
        help="continue a run from its latest checkpoint, with its saved config; "
        "--set run.total_steps=N runs it on to a larger budget",
    )
    p.add_argument(
        "--worker",
        metavar="RUN[@STEP]",
        default=None,
        help="Stage 2: the Stage-1 worker: a run directory (its newest checkpoint), RUN@STEP "
        "(the checkpoint at that env step, e.g. RUN@560k, the paper's worker) or a checkpoint "
        "folder; CONFIG is then a Stage-2 preset (default `stage2`: the one made for the "
        "worker's preset)",
    )


def resume_budget(overrides: list[str]) -> int | None:
    """``--set run.total_steps=N`` with ``--resume``: run on past the saved budget. The only
    ``--set`` a resume takes: anything else would make the run's second half another run's."""
    from rmtl.config.load import parse_override

    total = None
    for text in overrides:
        path, value = parse_override(text)
        if path != ["run", "total_steps"]:
            raise RmtlError(
                f"--set {text}: --resume continues a run with its saved config; of --set it "
                "takes only run.total_steps=N (to run on past the saved budget)"
            )
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise RmtlError(f"--set {text}: run.total_steps takes a whole number of env steps >= 1")
        total = value
    return total


def run(args) -> int:
    from rmtl.config.load import load_config
    from rmtl.train.run import run_training

    worker = getattr(args, "worker", None)
    if args.resume:
        if args.config != "smoke" or worker:
            raise RmtlError(
                "--resume continues a run with its saved config; drop CONFIG and --worker"
            )
        summary = run_training(
            resume_dir=Path(args.resume), total_steps=resume_budget(args.overrides)
        )
    elif worker:
        from rmtl.train.stage2 import stage2_config

        preset = "stage2" if args.config == "smoke" else args.config
        cfg, wckpt = stage2_config(preset, worker, args.overrides)
        print(f"Stage 2 ({cfg.preset}) over the worker {wckpt}")
        summary = run_training(cfg, argv=sys.argv)
    else:
        cfg = load_config(args.config, args.overrides)
        if cfg.selector.kind == "manager":
            raise RmtlError(
                f"{args.config}: a Stage-2 preset; give the Stage-1 worker with --worker RUN_DIR"
            )
        if cfg.needs_vlm and cfg.vlm.is_simulated:
            print(
                "note: vlm.model is simulated: a timing stand-in (sleeps a GPU's latency, "
                "embeds pixel subsamples); the reward is meaningless",
                file=sys.stderr,
            )
        elif cfg.distilled:
            from rmtl.vlm.student_folder import student_facts

            facts = student_facts(cfg.vlm.pretrained)
            print(
                f"note: the reward's VLM is a student DISTILLED from {facts.teacher}"
                + (
                    " (a PRIVILEGED teacher: what it knows came from simulator state)"
                    if facts.teacher_privileged
                    else ""
                )
                + f"; it reads pixels only ({facts.architecture} at {facts.resolution} px)",
                file=sys.stderr,
            )
        elif cfg.needs_vlm and cfg.vlm.pretrained is None and not cfg.privileged:
            print(
                "note: vlm.pretrained is null: RANDOM VLM weights, the reward is meaningless "
                "(fine for a smoke test; the paper run is `rmtl train paper/stage1_rmtl`)",
                file=sys.stderr,
            )
        summary = run_training(cfg, argv=sys.argv)
    run_dir = Path(summary["run_dir"])
    ev = summary["last_eval"]
    state = "interrupted at" if summary["interrupted"] else "finished at"
    print(f"run {state} {summary['env_steps']} env steps ({summary['steps_per_s']:.1f} steps/s)")
    if ev:
        print(
            f"eval success at d={ev['difficulty']}: {ev['success_rate']:.3f} over {ev['episodes']} episodes"
        )
    print(f"  logs:        {run_dir / 'metrics.csv'}  (TensorBoard: {run_dir / 'tb'})")
    print(f"  checkpoint:  {summary['checkpoint']}")
    if (run_dir / "success_curve.png").exists():
        print(f"  plot:        {run_dir / 'success_curve.png'}")
    print(f"  evaluate:    rmtl eval {run_dir} --episodes 1000")
    return 130 if summary["interrupted"] else 0
