"""``rmtl reproduce``: the paper's whole evidence as one resumable job (Stage 1 x baselines x seeds, ."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rmtl.commands._args import add_set
from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="the paper's whole evidence as one resumable job (Stage 1 x baselines x seeds, "
        "Stage 2, compare, figures, report.md)",
        description="Stage 1 for RMTL and every baseline/ablation x seeds (a sweep), Stage 2 over "
        "each RMTL worker (a sweep), rmtl compare per seed (manager, rule on the same worker, "
        "rule on the Stage-1 worker, non-hierarchical worker, single prompt), the reward report, "
        "rmtl figures, and report.md beside the paper's numbers. --reward surrogate|oracle are "
        "PRIVILEGED rehearsals that run on a CPU; vlm is the real run (weights + GPUs). Ctrl-C "
        "stops it; --resume continues.",
    )
    p.add_argument(
        "--reward",
        choices=["vlm", "surrogate", "oracle"],
        default="vlm",
        help="vlm: the paper's VLM (weights + GPU; default); surrogate / oracle: PRIVILEGED "
        "rehearsals that run on a CPU",
    )
    p.add_argument("--seeds", type=int, default=3, help="training seeds (0..N-1)")
    p.add_argument("--steps", type=int, default=600_000, help="Stage-1 env steps per run")
    p.add_argument(
        "--stage2-steps",
        type=int,
        default=None,
        help="Stage-2 env steps (default: a third of --steps; the paper: 200k after 600k)",
    )
    p.add_argument("--episodes", type=int, default=1000, help="paired seeds per compared policy")
    p.add_argument("--eval-episodes", type=int, default=200, help="each run's own final evaluation")
    p.add_argument("--report-episodes", type=int, default=20, help="episodes of the reward report")
    p.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        help="runs at once at most (default: as many as the CPUs/GPUs allow)",
    )
    p.add_argument(
        "--gpu-per-run",
        type=float,
        default=0.25,
        help="--reward vlm: the share of a GPU each run asks Ray for; the runs on a GPU share one "
        "copy of the VLM (vlm.backend=ray). 0: no GPU (with --set vlm.device=cpu) (default: 0.25)",
    )
    p.add_argument("--address", default=None, help="Ray cluster to join (default: a local one)")
    p.add_argument("--out", required=True, metavar="DIR", help="the job's folder")
    p.add_argument("--resume", action="store_true", help="continue the job in --out")
    p.add_argument("--dry-run", action="store_true", help="print and write the plan; run nothing")
    add_set(p, "--set", "overrides", "an override for every run of the job (repeatable)")
    add_set(
        p,
        "--stage2-set",
        "stage2_overrides",
        "an override for the Stage-2 runs only (selector.*, stage2.*; repeatable)",
    )


def run(args) -> int:
    from rmtl.sweep.reproduce import (
        DEFAULTS,
        PLAN_NAME,
        describe,
        gpus_reachable,
        make_plan,
        read_plan,
        reproduce,
        validate_plan,
    )

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RmtlError(f"--out {out}: a file is in the way; the job needs a folder")
    if args.resume:
        if not (out / PLAN_NAME).is_file():
            raise RmtlError(f"--resume: {out} has no {PLAN_NAME}; start it without --resume")
        plan = read_plan(out)
        changed = [
            f"--{k} {getattr(args, k)} (the plan has {plan.get(k)})"
            for k in ("reward", "seeds")
            if getattr(args, k) != plan.get(k) and getattr(args, k) != DEFAULTS[k]
        ]
        if changed:
            print(
                f"note: --resume continues the plan in {out / PLAN_NAME}; ignored: "
                + ", ".join(changed),
                file=sys.stderr,
            )
    else:
        left = {p.name for p in out.iterdir()} if out.is_dir() else set()
        if left - {PLAN_NAME}:  # a dry run's plan alone may be replaced
            raise RmtlError(
                f"{out} exists and is not empty: continue it with --resume, or pick another --out"
            )
        steps = args.steps
        plan = make_plan(
            args.reward,
            args.seeds,
            steps,
            args.stage2_steps if args.stage2_steps is not None else max(steps // 3, 1),
            args.episodes,
            out,
            overrides=args.overrides,
            report_episodes=args.report_episodes,
            eval_episodes=args.eval_episodes,
            stage2_overrides=args.stage2_overrides,
            max_concurrent=args.max_concurrent,
            gpu_per_run=args.gpu_per_run,
        )
    if not args.resume:
        validate_plan(plan)
    if not args.dry_run:
        from rmtl.vlm.shared import check_ray_address

        check_ray_address(args.address)  # before anything is written
        gpu = plan.get("sweeps", {}).get("stage1", {}).get("resources", {}).get("gpu", 0)
        if gpu and not gpus_reachable(args):
            raise RmtlError(
                f"--reward vlm: no GPU here (torch.cuda.is_available() is False) and no "
                f"--address: every run asks Ray for {gpu} of a GPU and would wait "
                "forever; run it where the GPUs are, join a GPU cluster with --address, or "
                "score on the CPU (slow) with --gpu-per-run 0 --set vlm.device=cpu"
            )
    print(describe(plan))
    if args.dry_run:
        out.mkdir(parents=True, exist_ok=True)
        (out / PLAN_NAME).write_text(json.dumps(plan, indent=1))
        print(f"(dry run: nothing ran; the plan is in {out / PLAN_NAME})")
        return 0
    return reproduce(plan, out, address=args.address)
