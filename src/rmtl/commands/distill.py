"""``rmtl distill``: train a small student image encoder from a teacher VLM (rewards that read pixels)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rmtl.commands._args import add_set
from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "distill",
        help="train a small student image encoder from a teacher VLM (rewards that read pixels)",
        description="Collect rendered frames of every view from the task's scripted expert, its "
        "failures, noisy and random rollouts across start difficulties; label them with the "
        "teacher's image embeddings; train a small open_clip image tower (random init) + linear "
        "head to match the teacher's standardised prompt cosines. DIR becomes a student folder "
        "(model.safetensors + config.json) that any preset loads with vlm.pretrained=DIR. The "
        "student of the PRIVILEGED surrogate is labelled DISTILLED from a PRIVILEGED teacher.",
    )
    p.add_argument(
        "teacher",
        nargs="?",
        default="surrogate",
        help="preset whose VLM is the teacher (default: surrogate, PRIVILEGED; with weights: "
        "paper/stage1_rmtl)",
    )
    add_set(
        p,
        "--set",
        "overrides",
        "override a config value: distill.* for the student and data (rmtl config surrogate "
        "--docs lists them), anything else for the teacher (repeatable)",
    )
    p.add_argument("--out", required=True, help="the student folder to write")
    p.add_argument("--resume", action="store_true", help="continue a killed distillation in --out")
    p.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="with --resume: the on-policy refresh -- roll out RUN's trained policy "
        "(distill.policy_episodes), label the frames with the teacher, fine-tune the student on "
        "all the data (distill.refresh_epochs); the student before it stays in DIR/before-refresh",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bars (as --set run.progress=false)"
    )


def signal_lines(v: dict, where: str) -> list[str]:
    """What the student follows of its teacher within a view (``validation``'s ``signal``), and a
    warning where it follows it on no prompt."""
    from rmtl.vlm.student_folder import signal_figures

    sig = v.get("signal")
    if not sig or not sig["within_view_corr"]:
        return []
    th = sig["threshold"]
    lines = [
        f"  within-view correlation with the teacher ({where}; a prompt's cosine minus the "
        f"baseline's): {signal_figures(sig)}; above {th:.3f} (3 standard errors): "
        + (", ".join(sig["follows"]) or "none")
        + (
            f"; below -{th:.3f} (reversed): {', '.join(sig['reversed'])}"
            if sig.get("reversed")
            else ""
        )
    ]
    if not sig["follows"]:
        lines.append(
            f"  warning: {where}, this student follows its teacher within a view on no prompt: "
            "its reward would be its own function of the image, not the teacher's (a student of "
            "the zero-signal surrogate looks like this); check the teacher, or distil with more "
            "data"
        )
    return lines


def run(args) -> int:
    from rmtl.config.load import load_config
    from rmtl.distill.command import (
        CONFIG_COPY,
        REFRESH_KEYS,
        RESUME_KEYS,
        RUN_INFO,
        check_teacher,
        distill,
        refresh,
    )
    from rmtl.run.fs import check_can_create

    out = Path(args.out).expanduser()
    if args.resume:
        saved = out / CONFIG_COPY
        if not saved.is_file():
            raise RmtlError(f"--resume: {out} holds no distillation ({CONFIG_COPY} missing)")
        takes = RESUME_KEYS + (REFRESH_KEYS if args.policy else ())
        applied = [o for o in args.overrides if o.split("=", 1)[0] in takes]
        cfg = load_config(saved, applied)
        ignored = [o for o in args.overrides if o not in applied]
        if ignored:
            print(
                f"note: --resume uses the config saved in {saved}; ignored: "
                + " ".join(f"--set {o}" for o in ignored)
                + f" (only {', '.join(takes)} apply"
                + (")" if args.policy else "; with --policy also the refresh's keys)"),
                file=sys.stderr,
            )
    else:
        cfg = load_config(args.teacher, args.overrides)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise RmtlError(f"--out: {out} exists and is not empty; choose another or --resume it")
        check_teacher(cfg)
        check_can_create(out, "--out")
    bars = not args.no_progress and cfg.run.progress
    if args.policy:
        if not args.resume:
            raise RmtlError(
                "--policy refreshes an existing student: rmtl distill --out DIR --resume "
                "--policy RUN"
            )
        meta = refresh(cfg, out, args.policy, progress_bar=bars)
        r = meta["refresh"]
        b, a = r["held_out_error"]["before"], r["held_out_error"]["after"]
        rnd = r.get("round", 0)
        print(
            f"student in {out} refreshed on {r['data']['rollouts']} rollouts of {args.policy}"
            + (f" (round {rnd}; the fine-tuning saw every round's rollouts)" if rnd else "")
        )
        print(
            "  held-out error on the policy's rollouts (standardised cosine RMSE): "
            f"{b['policy_rollouts']['rmse_std']:.3f} before, {a['policy_rollouts']['rmse_std']:.3f} "
            f"after; on the base rollouts {b['base_rollouts']['rmse_std']:.3f} -> "
            f"{a['base_rollouts']['rmse_std']:.3f}; teacher images {r['data']['teacher_images']}"
        )
        for line in signal_lines(a["policy_rollouts"], "on the policy's rollouts"):
            print(line)
        before = out / ("before-refresh" if not rnd else f"before-refresh{rnd}")
        print(f"  the student before this refresh: {before}")
        return 0
    created = not out.exists()
    try:
        meta = distill(cfg, out, resume=args.resume, progress_bar=bars)
    except RmtlError:
        if created and out.exists() and not any((out / "data").glob("shard-*.npz")):
            import shutil

            shutil.rmtree(out, ignore_errors=True)  # nothing collected: leave nothing behind
        raise
    v = meta["training"]["validation"] or {}
    t = meta["teacher"]
    tag = " (DISTILLED from a PRIVILEGED teacher)" if t["privileged"] else " (DISTILLED)"
    print(f"student written to {out}{tag}")
    print(
        f"  {meta['architecture']} at {meta['resolution']} px, {meta['parameters'] / 1e6:.2f}M "
        f"parameters, {meta['flops_per_image'] / 1e9:.3f} GFLOP per image"
    )
    d = meta["data"]
    print(
        f"  data: {d['rollouts']} rollouts, {d['frames']} frames, teacher images "
        f"{d['teacher_images']} (collected in {meta['wall_s']['collect']} s)"
    )
    if v:
        views = ", ".join(f"{k} {x:.3f}" for k, x in v["per_view_rmse_std"].items())
        print(
            f"  held-out error (standardised cosine RMSE): {v['rmse_std']:.3f}; per view: {views}"
        )
        for line in signal_lines(v, "held out"):
            print(line)
    # the teacher's own preset: it is of the student's task and scores the student's prompts
    print(f"  use it: rmtl train {cfg.preset} --set vlm.pretrained={out}")
    (out / RUN_INFO).write_text(json.dumps({"argv": sys.argv, "teacher": args.teacher}) + "\n")
    return 0
