"""Benchmark: the Gymnasium wrapper's overhead over the bare scorer, side by side.

bare    = what a user writes by hand around the model: ``env.step``, ``env.render`` and
          ``RewardModel.score`` of the frame under the step's micro-task;
wrapper = ``MicroTaskReward.step`` on the same env and model (the same work plus the micro-task
          choice, the shaping, the bonus and ``info``).

Both run in one process on Gymnasium's Pusher-v5 (rgb_array at the model's input size),
interleaved in blocks. Prints ms per step of each and the ratio wrapper / bare (judged: close
to 1).

    python bench/reward_api.py [--model PE-Core-T-16-384 --size 64] [--steps 200 --blocks 4]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import rmtl  # noqa: F401  (MUJOCO_GL=egl)


def main(argv=None) -> int:
    import gymnasium as gym

    from rmtl.reward import MicroTaskReward, RewardModel

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="PE-Core-T-16-384")
    ap.add_argument("--size", type=int, default=64, help="model input and render size")
    ap.add_argument("--steps", type=int, default=200, help="steps per block")
    ap.add_argument("--blocks", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = RewardModel.from_pretrained(
        args.model,
        pretrained=None,
        prompts=["reach the puck", "push the puck"],
        baseline="a robot arm",
        image_size=args.size,
        device="cpu",
    )

    def pick(obs):
        return int(np.linalg.norm(obs[14:17] - obs[17:20]) < 0.1)

    def env():
        return gym.make("Pusher-v5", render_mode="rgb_array", width=args.size, height=args.size)

    bare_env, wrapped = env(), MicroTaskReward(env(), model, pick)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (args.steps, 7)).astype(np.float32)
    times = {"bare": [], "wrapper": []}
    for _ in range(args.blocks):
        obs, _ = bare_env.reset(seed=0)
        t0 = time.perf_counter()
        for a in acts:
            k = pick(obs)
            obs, *_ = bare_env.step(a)
            model.score(np.ascontiguousarray(bare_env.render())[None, None], k)
        times["bare"].append((time.perf_counter() - t0) / args.steps)
        wrapped.reset(seed=0)
        t0 = time.perf_counter()
        for a in acts:
            wrapped.step(a)
        times["wrapper"].append((time.perf_counter() - t0) / args.steps)
    bare_env.close(), wrapped.close()
    bare, wrap = np.median(times["bare"]), np.median(times["wrapper"])
    print(
        f"model {args.model} (random weights) at {args.size} px, {args.threads} thread(s), "
        f"{args.blocks} blocks x {args.steps} steps, medians"
    )
    print(f"bare (step + render + score): {bare * 1e3:.2f} ms/step")
    print(f"MicroTaskReward.step:          {wrap * 1e3:.2f} ms/step")
    print(f"ratio wrapper / bare: {wrap / bare:.3f} (overhead {(wrap - bare) * 1e3:.2f} ms/step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
