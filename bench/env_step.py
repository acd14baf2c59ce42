"""Env step rate of a task's FetchTaskEnv (no rendering): the cached observation against
gymnasium-robotics' stock one, side by side in one run (interleaved rounds, same actions).

    .venv/bin/python bench/env_step.py [--task fetch_lift] [--steps 2000] [--rounds 5]

Variants: ``before`` = the stock observation computed twice per step (the base env's step, then
the wrapper's own call, as rmtl did before the cache); ``stock`` = the stock observation once per
step; ``cached`` = what rmtl runs now. Judged by the ratio cached / before (median over rounds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rmtl.envs.make import make_env
from rmtl.tasks import get_task


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="fetch_lift")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    env = make_env(get_task(a.task))
    base = env._base
    stock = super(type(base), base).generate_mujoco_observations
    actions = np.random.default_rng(0).uniform(-1, 1, (a.steps, 4))
    step = env.step

    def twice(action):
        out = step(action)
        base._get_obs()  # the wrapper's second observation, as before the cache
        return out

    def run(variant: str) -> float:
        if variant == "cached":
            base.__dict__.pop("generate_mujoco_observations", None)
        else:
            base.generate_mujoco_observations = stock
        go = twice if variant == "before" else step
        env.reset(seed=0)
        t0 = time.perf_counter()
        for i in range(a.steps):
            _, _, term, trunc, _ = go(actions[i])
            if term or trunc:
                env.reset()
        return a.steps / (time.perf_counter() - t0)

    rates: dict[str, list[float]] = {"before": [], "stock": [], "cached": []}
    for _ in range(a.rounds):
        for v in rates:
            rates[v].append(run(v))
    env.close()
    for v, r in rates.items():
        print(f"{v:>7}: {np.median(r):7.0f} steps/s (median of {a.rounds} rounds of {a.steps})")
    ratio = np.median(np.array(rates["cached"]) / np.array(rates["before"]))
    print(f"cached / before: {ratio:.2f}x (median per-round ratio); task {a.task}, one env")


if __name__ == "__main__":
    main()
