"""Benchmark: env step + 6 rendered views, the fast path against the plain path.

fast  = rmtl's MultiViewRenderer: one GL context per env, multisampling off, all views drawn
        into one offscreen buffer and read back once (what training uses).
plain = gymnasium's ``env.render()`` once per camera (the default MuJoCo offscreen viewer,
        multisampled), i.e. what a VLM-RM-style loop does.

Both run the same seeded episode with the same actions, interleaved in blocks so machine noise
hits both alike. Prints env-steps/s, ms/step and the ratio (fast time / plain time; target at
448 px: <= 0.5).

    python bench/render.py [--steps 40] [--resolutions 224,448,720]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import rmtl  # noqa: F401  (sets MUJOCO_GL=egl)
from rmtl.envs.fetch import FetchTaskEnv
from rmtl.tasks import get_task
from rmtl.tasks.fetch_common import FETCH_CAMERAS as DEFAULT_CAMERAS


def run_block(env, plain: bool, actions, seed: int) -> float:
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
        if plain:
            env.render_views_plain()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40, help="steps per block")
    ap.add_argument("--blocks", type=int, default=3, help="interleaved blocks per path")
    ap.add_argument("--resolutions", default="224,448,720")
    args = ap.parse_args()
    names = list(DEFAULT_CAMERAS)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(args.steps, 4))
    print(f"{'px':>5} {'path':>6} {'steps/s':>9} {'ms/step':>9}")
    rows = []
    for res in [int(r) for r in args.resolutions.split(",")]:
        fast = FetchTaskEnv(get_task(), cameras=names, width=res)
        plain = FetchTaskEnv(
            get_task(), cameras=names, width=res, render_mode="rgb_array", fast_render=False
        )
        run_block(fast, False, actions[:3], 0)  # warm-up: contexts, shaders
        run_block(plain, True, actions[:3], 0)
        t_fast = t_plain = 0.0
        for b in range(args.blocks):
            t_fast += run_block(fast, False, actions, b)
            t_plain += run_block(plain, True, actions, b)
        n = args.steps * args.blocks
        for name, t in (("fast", t_fast), ("plain", t_plain)):
            print(f"{res:>5} {name:>6} {n / t:>9.1f} {1000 * t / n:>9.2f}")
        ratio = t_fast / t_plain
        rows.append((res, ratio))
        print(f"{res:>5} ratio fast/plain time per step = {ratio:.3f}")
        fast.close()
        plain.close()
    print("summary: " + ", ".join(f"{r}px {x:.3f}x" for r, x in rows))


if __name__ == "__main__":
    main()
