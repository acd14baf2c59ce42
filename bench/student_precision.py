"""Benchmark: a distilled student's reward in fp32 against bf16 autocast on this CPU.

A pixel run on the CPU waits for its student (PE-Core-T at 96 px scores ~120 images/s on one
core; six views per env step). ``vlm.precision=bf16`` runs the student under bf16 autocast
(``auto`` keeps fp32 on the CPU). This bench measures, side by side in one run, what it buys and
what it costs: images/s of both, interleaved in blocks so machine noise hits both alike, and
the ratio; and, on the reward report's own episodes (its scripted expert and failures, seeds
0..), how far bf16 moves each step's reward -- the active micro-task's score per view, through
the training reward's scorer -- against the spread of the fp32 rewards (the signal).

    python bench/student_precision.py STUDENT_DIR [--preset surrogate] [--episodes 3] [--json OUT]

The reward's quality under bf16 is measured by the reward report:
``rmtl reward-report PRESET --set vlm.pretrained=STUDENT_DIR --set vlm.precision=bf16``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import rmtl  # noqa: F401  (sets MUJOCO_GL=egl)


def img_per_s(embedder, batch: np.ndarray) -> float:
    t0 = time.perf_counter()
    embedder.embed_images(batch)
    return batch.shape[0] / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("student", help="a student folder (rmtl distill --out)")
    ap.add_argument("--preset", default="surrogate", help="the preset whose reward it scores")
    ap.add_argument("--episodes", type=int, default=3, help="expert and failed episodes each")
    ap.add_argument("--batch", type=int, default=96, help="images per timed call")
    ap.add_argument("--blocks", type=int, default=3, help="interleaved timed blocks per precision")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from rmtl.config.load import load_config
    from rmtl.eval.report import record_episodes
    from rmtl.run.build import make_embedder, make_reward_model

    models = {}
    for p in ("fp32", "bf16"):
        cfg = load_config(args.preset, [f"vlm.pretrained={args.student}", f"vlm.precision={p}"])
        models[p] = make_reward_model(cfg, make_embedder(cfg))
    # the report's episodes, embedded once in fp32 as they are recorded
    eps = record_episodes(cfg, models["fp32"], args.episodes, 0, 1.0, False, keep_frames=True)
    eps = [e for e in eps if e.kind != "reversed"]  # the expert's frames again, backwards
    a = np.concatenate(
        [models["fp32"].score_embeddings(torch.as_tensor(e.embeddings), e.phases) for e in eps]
    )
    b = np.concatenate(
        [
            models["bf16"].score_embeddings(models["bf16"].embed_views(e.frames), e.phases)
            for e in eps
        ]
    )
    diff = np.abs(b - a)  # (steps, V): per view
    mean_diff = np.abs(b.mean(1) - a.mean(1))  # the six-view mean, which the reward reads
    spread, mean_spread = float(a.std()), float(a.mean(1).std())

    frames = np.concatenate([e.frames for e in eps])
    pool = frames.reshape(-1, *frames.shape[2:])
    batch = pool[np.arange(args.batch) % len(pool)]
    emb = {p: m.embedder for p, m in models.items()}
    img_per_s(emb["fp32"], batch), img_per_s(emb["bf16"], batch)  # warm-up
    t = {"fp32": [], "bf16": []}
    for _ in range(args.blocks):
        for p in t:
            t[p].append(img_per_s(emb[p], batch))
    r32, r16 = float(np.median(t["fp32"])), float(np.median(t["bf16"]))
    meta = emb["fp32"].meta
    out = {
        "student": args.student,
        "architecture": meta["architecture"],
        "resolution": meta["resolution"],
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": args.threads,
        "episodes": len(eps),
        "steps": int(a.shape[0]),
        "views": int(a.shape[1]),
        "img_per_s": {"fp32": r32, "bf16": r16},
        "speedup_bf16": r16 / r32,
        "per_view_reward": {
            "mean_abs_diff": float(diff.mean()),
            "max_abs_diff": float(diff.max()),
            "fp32_spread": spread,
        },
        "view_mean_reward": {
            "max_abs_diff": float(mean_diff.max()),
            "fp32_spread": mean_spread,
            "max_diff_over_spread": float(mean_diff.max() / mean_spread),
        },
    }
    print(
        f"{meta['architecture']} at {meta['resolution']} px, {args.threads} thread(s), "
        f"{out['cpu_capability']}: fp32 {r32:.0f} img/s, bf16 {r16:.0f} img/s "
        f"-> ratio bf16/fp32 {r16 / r32:.2f}x"
    )
    print(
        f"  reward per view |bf16 - fp32|: mean {diff.mean():.2e}, max {diff.max():.2e}, against "
        f"an fp32 spread of {spread:.2e}; six-view mean: max {mean_diff.max():.2e} "
        f"({mean_diff.max() / mean_spread:.1%} of its spread {mean_spread:.2e})"
    )
    print(f"  on {a.shape[0]} steps x {a.shape[1]} views of {len(eps)} expert and failed episodes")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
