"""What a distilled student saves: FLOPs per image, img/s, and a whole Stage-1 run's VLM compute.

    python bench/distill_cost.py STUDENT_DIR [--steps 300000] [--views 6] [--teacher PE-Core-bigG-14-448]
    python bench/distill_cost.py STUDENT_DIR --steps 100000 --paper-steps 600000 --policy-steps 40000
    python bench/distill_cost.py --arch PE-Core-T-16-384 --resolution 64   # no folder: the architecture

FLOPs are counted by ``torch.utils.flop_counter`` on one forward pass: the teacher's on the meta
device (no weights, no memory; bigG-448 in seconds), the student's on the CPU. Throughput is the
student's on this machine (fp32, one torch thread and all threads, a batch of 96 = one step of 16
envs x 6 views); with CUDA also on the GPU (bf16). The whole-run figure is

    paper:   paper_steps x views x teacher FLOPs
    student: teacher_images x teacher FLOPs              (labelling the distillation frames,
                                                          every refresh round's included)
             + 3 x train_frames x epochs x student FLOPs  (training: forward + backward ~ 3x;
                                                          the base training and each refresh's)
             + steps x views x student FLOPs             (the run itself)
             + policy_steps x views x student FLOPs      (the runs that trained the policies a
                                                          refresh rolled out, through the student)

and the ratio paper / student is what the brief judges (target: >= 100). ``--paper-steps``
(default ``--steps``) compares runs at the same success rather than the same length: the paper's
Stage 1 is 600k steps; a student run that reaches that success sooner passes ``--steps`` its own
length. The teacher images are the folder's own count: for a student of the surrogate they are
what a user with the real teacher would pay to label the same frames.
"""

from __future__ import annotations

import argparse
import json
import time


def teacher_flops(name: str, size: int | None) -> float:
    import logging

    import open_clip
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    logging.getLogger().setLevel(logging.ERROR)
    with torch.device("meta"):
        m = open_clip.create_model(name, pretrained=None, device="meta")
        s = size or m.visual.preprocess_cfg["size"]
        s = s[0] if isinstance(s, (list, tuple)) else s
        with FlopCounterMode(display=False) as fc:
            m.encode_image(torch.zeros(1, 3, s, s))
    return float(fc.get_total_flops()), int(s)


def img_per_s(model, device: str, batch: int, iters: int, dtype=None) -> float:
    import contextlib

    import torch

    x = torch.randint(0, 256, (batch, model.resolution, model.resolution, 3), dtype=torch.uint8)
    x = x.to(device)
    ctx = torch.autocast(device_type="cuda", dtype=dtype) if dtype else contextlib.nullcontext()
    with torch.no_grad(), ctx:
        model.embed_uint8(x)
        if device == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        for _ in range(iters):
            model.embed_uint8(x)
        if device == "cuda":
            torch.cuda.synchronize()
    return batch * iters / (time.perf_counter() - t0)


TARGET_RATIO = 100
"""The whole-run ratio paper / student the brief asks for."""


def whole_run(
    meta: dict,
    s_flops: float,
    t_flops: float,
    steps: int,
    views: int,
    paper_steps: int | None = None,
    policy_steps: int = 0,
) -> dict:
    """The whole-run VLM compute of a student folder's ``config.json`` (``meta``) and a
    ``steps``-step run through it against the paper's ``paper_steps`` (default ``steps``) x
    ``views`` teacher calls. Every refresh round's teacher labels and fine-tuning count (a
    refreshed student's ``teacher_images_total``), and so do the ``policy_steps`` env steps of
    the runs whose policies the refreshes rolled out (through the student)."""
    paper_steps = steps if paper_steps is None else paper_steps
    data, tr = meta["data"], meta["training"]
    teacher_images = int(data.get("teacher_images_total", data["teacher_images"]))
    rounds = [*meta.get("refresh_history", []), *([meta["refresh"]] if "refresh" in meta else [])]
    seen = [tr] + [r["training"] for r in rounds]
    train = sum(3.0 * t["train_frames"] * t["epochs"] * s_flops for t in seen)
    run = float(steps) * views * s_flops
    policies = float(policy_steps) * views * s_flops
    paper = float(paper_steps) * views * t_flops
    labelling = teacher_images * t_flops
    # the most teacher labels a student of this size and training may cost for the ratio to
    # reach the target, at these run lengths (training and the runs held as they are)
    budget = (paper / TARGET_RATIO - train - run - policies) / t_flops
    return {
        "steps": steps,
        "paper_steps": paper_steps,
        "policy_steps": policy_steps,
        "views": views,
        "paper_flop": paper,
        "student_flop": {
            "labelling": labelling,
            "training": train,
            "run": run,
            "refresh_policies": policies,
        },
        "ratio_paper_over_student": paper / (labelling + train + run + policies),
        "teacher_images": teacher_images,
        "refresh_rounds": len(rounds),
        f"teacher_images_for_ratio_{TARGET_RATIO}": max(0, int(budget)),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("student", nargs="?", help="a student folder (rmtl distill --out)")
    ap.add_argument("--arch", default="PE-Core-T-16-384", help="without a folder: architecture")
    ap.add_argument("--resolution", type=int, default=64, help="without a folder: input size")
    ap.add_argument("--teacher", default="PE-Core-bigG-14-448", help="the paper's VLM")
    ap.add_argument("--steps", type=int, default=600_000, help="env steps of the Stage-1 run")
    ap.add_argument(
        "--paper-steps",
        type=int,
        default=None,
        help="env steps of the paper's bigG run compared against (default: --steps)",
    )
    ap.add_argument(
        "--policy-steps",
        type=int,
        default=0,
        help="env steps of the runs that trained the policies the refreshes rolled out",
    )
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--batch", type=int, default=96)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)

    import torch

    from rmtl.vlm.student import StudentEncoder, count_flops, load_student

    if args.student:
        model, meta = load_student(args.student)
    else:
        torch.manual_seed(0)
        model, meta = StudentEncoder(args.arch, args.resolution, 1280), {}
    model.eval()
    s_flops = count_flops(model)
    t_flops, t_size = teacher_flops(args.teacher, None)
    out = {
        "student": {"architecture": model.architecture, "resolution": model.resolution},
        "teacher": {"model": args.teacher, "resolution": t_size},
        "gflop_per_image": {"student": s_flops / 1e9, "teacher": t_flops / 1e9},
        "flop_ratio_per_image": t_flops / s_flops,
    }
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out["cpu_img_per_s_1_thread"] = img_per_s(model, "cpu", args.batch, args.iters)
    torch.set_num_threads(threads)
    out[f"cpu_img_per_s_{threads}_threads"] = img_per_s(model, "cpu", args.batch, args.iters)
    if torch.cuda.is_available():
        gm = model.to("cuda")
        out["gpu"] = {
            "device": torch.cuda.get_device_name(),
            **{
                f"img_per_s_batch_{b}": img_per_s(gm, "cuda", b, 20, torch.bfloat16)
                for b in (96, 1024)
            },
        }
        model = gm.to("cpu")
    if meta.get("data"):
        out["whole_run"] = whole_run(
            meta, s_flops, t_flops, args.steps, args.views, args.paper_steps, args.policy_steps
        )
    print(
        f"per image: student {out['gflop_per_image']['student']:.3f} GFLOP "
        f"({model.architecture} at {model.resolution} px), teacher "
        f"{out['gflop_per_image']['teacher']:.0f} GFLOP ({args.teacher} at {t_size} px): "
        f"ratio {out['flop_ratio_per_image']:,.0f}x"
    )
    print(
        f"student on this CPU: {out['cpu_img_per_s_1_thread']:.0f} img/s (1 thread), "
        f"{out[f'cpu_img_per_s_{threads}_threads']:.0f} img/s ({threads} threads)"
    )
    if "gpu" in out:
        g = out["gpu"]
        print(
            f"student on {g['device']}: {g['img_per_s_batch_96']:.0f} img/s (batch 96), "
            f"{g['img_per_s_batch_1024']:.0f} img/s (batch 1024), bf16"
        )
    if "whole_run" in out:
        w = out["whole_run"]
        s = w["student_flop"]
        rounds = w["refresh_rounds"]
        policies = (
            f" + {s['refresh_policies']:.2e} (the {w['policy_steps']:,} steps that trained the "
            "refresh's policies)"
            if w["policy_steps"]
            else ""
        )
        print(
            f"the paper's {w['paper_steps']:,}-step Stage-1 run, {w['views']} views: "
            f"{w['paper_flop']:.2e} FLOP; a {w['steps']:,}-step student run: "
            f"{s['labelling']:.2e} (labelling {w['teacher_images']:,} frames"
            f"{f', {rounds} refresh round(s) included' if rounds else ''}) + "
            f"{s['training']:.2e} (training) + {s['run']:.2e} (the run){policies} -> ratio "
            f"{w['ratio_paper_over_student']:,.0f}x"
        )
        print(
            f"  for {TARGET_RATIO}x at these run lengths the labels may number at most "
            f"{w[f'teacher_images_for_ratio_{TARGET_RATIO}']:,} (this student: "
            f"{w['teacher_images']:,}; distill.label_every and distill.episodes set them)"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
