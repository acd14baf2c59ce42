"""Benchmark: a distilled student's reward in fp32 against bf16 autocast on this CPU.

A pixel run on the CPU waits for its student (PE-Core-T at 96 px scores ~130 images/s on one
core; six views per env step). ``vlm.precision=bf16`` runs the student under bf16 autocast
(``auto`` keeps fp32 on the CPU). This bench measures, side by side in one run, what it buys and
what it costs: images/s of both, interleaved in blocks so machine noise hits both alike, and
the ratio; and, on real frames (the task's scripted expert at the student's resolution and
views), how far bf16 moves each frame's per-micro-task scores, against the spread of the fp32
scores over the frames (the signal the reward is made of).

    python bench/student_precision.py STUDENT_DIR [--episodes 3] [--blocks 3] [--json OUT]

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


def expert_frames(meta: dict, episodes: int, every: int) -> np.ndarray:
    """``(n, V, H, W, 3)`` uint8: every ``every``-th step of ``episodes`` scripted expert episodes."""
    from rmtl.envs.fetch import FetchTaskEnv
    from rmtl.tasks import get_task

    task = get_task(meta["task"])
    env = FetchTaskEnv(task, cameras=list(meta["views"]), width=int(meta["resolution"]))
    expert = task.make_expert("expert")
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        expert.reset()
        t, done = 0, False
        while not done:
            obs, _, term, trunc, _ = env.step(expert(obs))
            done = term or trunc
            if t % every == 0:
                out.append(env.render_views().copy())
            t += 1
    env.close()
    return np.stack(out)


def scores(embedder, scorer, frames: np.ndarray) -> np.ndarray:
    """``(n, V, K)`` per-view scores of every micro-task's target."""
    n, v = frames.shape[:2]
    emb = embedder.embed_images(frames.reshape(n * v, *frames.shape[2:]))
    k = scorer.targets.shape[0]
    out = [scorer(emb, torch.full((n * v,), j, dtype=torch.long)) for j in range(k)]
    return torch.stack(out, -1).reshape(n, v, k).cpu().numpy()


def img_per_s(embedder, batch: torch.Tensor) -> float:
    t0 = time.perf_counter()
    embedder.embed_images(batch)
    return batch.shape[0] / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("student", help="a student folder (rmtl distill --out)")
    ap.add_argument("--episodes", type=int, default=3, help="scripted expert episodes")
    ap.add_argument("--every", type=int, default=2, help="keep every n-th step's views")
    ap.add_argument("--batch", type=int, default=96, help="images per timed call")
    ap.add_argument("--blocks", type=int, default=3, help="interleaved timed blocks per precision")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--alpha", type=float, default=None, help="scorer alpha (default: rmtl's)")
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from rmtl.config.schema import ScorerConfig
    from rmtl.vlm.scorer import ProjectionScorer
    from rmtl.vlm.student import StudentEmbedder

    fp32 = StudentEmbedder(args.student, device="cpu", precision="fp32")
    bf16 = StudentEmbedder(args.student, device="cpu", precision="bf16")
    meta = fp32.meta
    roles = dict(zip(meta["prompt_roles"], meta["prompts"]))
    targets = [roles[r] for r in sorted(r for r in roles if r.startswith("target"))]
    alpha = ScorerConfig().alpha if args.alpha is None else args.alpha
    scorer = ProjectionScorer(
        fp32.embed_text(targets), fp32.embed_text([roles["baseline"]])[0], alpha=alpha
    )

    frames = expert_frames(meta, args.episodes, args.every)
    a, b = scores(fp32, scorer, frames), scores(bf16, scorer, frames)
    spread = a.reshape(-1, a.shape[-1]).std(0)  # fp32 scores' spread over frames and views
    diff = np.abs(b - a).reshape(-1, a.shape[-1])
    # the multi-view mean is what the reward reads
    mean_diff = np.abs(b.mean(1) - a.mean(1))
    mean_spread = a.mean(1).std(0)

    pool = torch.as_tensor(frames.reshape(-1, *frames.shape[2:]))
    batch = pool[torch.arange(args.batch) % pool.shape[0]]
    img_per_s(fp32, batch), img_per_s(bf16, batch)  # warm-up
    t32, t16 = [], []
    for _ in range(args.blocks):
        t32.append(img_per_s(fp32, batch))
        t16.append(img_per_s(bf16, batch))
    r32, r16 = float(np.median(t32)), float(np.median(t16))
    out = {
        "student": args.student,
        "architecture": meta["architecture"],
        "resolution": meta["resolution"],
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": args.threads,
        "frames": int(frames.shape[0]),
        "views": int(frames.shape[1]),
        "img_per_s": {"fp32": r32, "bf16": r16},
        "speedup_bf16": r16 / r32,
        "per_view_score": {
            "max_abs_diff": diff.max(0).tolist(),
            "mean_abs_diff": diff.mean(0).tolist(),
            "fp32_spread": spread.tolist(),
        },
        "view_mean_score": {
            "max_abs_diff": mean_diff.max(0).tolist(),
            "fp32_spread": mean_spread.tolist(),
            "diff_over_spread": (mean_diff.max(0) / mean_spread).tolist(),
        },
    }
    print(
        f"{meta['architecture']} at {meta['resolution']} px, {args.threads} thread(s), "
        f"{torch.backends.cpu.get_cpu_capability()}: fp32 {r32:.0f} img/s, bf16 {r16:.0f} img/s "
        f"-> ratio bf16/fp32 {r16 / r32:.2f}x"
    )
    for j, _ in enumerate(targets):
        print(
            f"  micro-task {j} ({meta['prompt_roles'][1 + j]}): per-view score |bf16 - fp32| "
            f"mean {diff[:, j].mean():.2e}, max {diff[:, j].max():.2e} against an fp32 spread "
            f"of {spread[j]:.2e}; six-view mean max {mean_diff[:, j].max():.2e} "
            f"({mean_diff[:, j].max() / mean_spread[j]:.1%} of its spread)"
        )
    print(f"  on {frames.shape[0]} expert steps x {frames.shape[1]} views")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
